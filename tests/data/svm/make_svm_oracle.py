"""Oracle for tests/svm_libsvm.rs: scikit-learn's SVC (libsvm 3.x inside) on seeded Gaussian
classes. Writes train.csv and test.csv (label, then the features) and libsvm.csv (per test
sample: libsvm's one-against-one decision values in the pair order (0,1), (0,2), ..., (1,2), ...,
positive for the lower class, then its predict_proba row).

    .venv/bin/pip install numpy scikit-learn
    .venv/bin/python tests/data/svm/make_svm_oracle.py
"""
import os
import numpy as np
import sklearn
from sklearn.svm import SVC

HERE = os.path.dirname(os.path.abspath(__file__))
CLASSES, DIM, PER_CLASS, TEST = 4, 8, 40, 100
C, GAMMA = 10.0, 0.5

rng = np.random.default_rng(2016)
centres = rng.uniform(-1.0, 1.0, size=(CLASSES, DIM))

def draw(n):
    y = rng.integers(0, CLASSES, size=n)
    x = centres[y] + rng.normal(0.0, 0.45, size=(n, DIM))
    return x.astype(np.float32), y

xtr = np.concatenate([centres[c] + rng.normal(0.0, 0.45, size=(PER_CLASS, DIM)) for c in range(CLASSES)]).astype(np.float32)
ytr = np.repeat(np.arange(CLASSES), PER_CLASS)
xte, yte = draw(TEST)

svm = SVC(C=C, gamma=GAMMA, kernel="rbf", tol=1e-7, shrinking=True,
          decision_function_shape="ovo", probability=True, random_state=0)
svm.fit(xtr.astype(np.float64), ytr)
dec = svm.decision_function(xte.astype(np.float64))
proba = svm.predict_proba(xte.astype(np.float64))

def write(name, x, y):
    with open(os.path.join(HERE, name), "w") as f:
        for xi, yi in zip(x, y):
            f.write(",".join([str(int(yi))] + [repr(float(v)) for v in xi]) + "\n")

write("train.csv", xtr, ytr)
write("test.csv", xte, yte)
with open(os.path.join(HERE, "libsvm.csv"), "w") as f:
    f.write(f"# scikit-learn {sklearn.__version__} SVC(C={C}, gamma={GAMMA}, tol=1e-7), "
            f"{len(svm.support_)} support vectors\n")
    for d, p in zip(dec, proba):
        f.write(",".join(repr(float(v)) for v in list(d) + list(p)) + "\n")
print("support vectors", len(svm.support_), "train accuracy", svm.score(xtr, ytr), "test accuracy", svm.score(xte, yte))
