//! The map-side cloud stages (paper Sections 2.4–2.6): statistical outlier removal, RANSAC plane
//! and Euclidean clusters, on seeded synthetic clouds (against brute-force references of the same
//! definitions) and on real clouds against PCL 1.13 outputs (tests/data/clouds, see its README).

use std::path::PathBuf;

use aerograsp::geometry::PointCloud;
use aerograsp::stages::clusters::{centroid, euclidean_clusters, ClusterParams};
use aerograsp::stages::outliers::{remove_outliers, OutlierParams};
use aerograsp::stages::plane::{ransac_plane, remove_indices, PlaneParams};
use aerograsp::stages::search::dist2;

// ---------------------------------------------------------------------------------------------
// Helpers

/// SplitMix64: seeded, reproducible synthetic clouds.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    /// Standard normal (Box–Muller).
    fn gauss(&mut self) -> f64 {
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

fn p3(x: f64, y: f64, z: f64) -> [f32; 3] {
    [x as f32, y as f32, z as f32]
}

fn blob(rng: &mut Rng, c: [f64; 3], sigma: f64, n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|_| {
            p3(
                c[0] + sigma * rng.gauss(),
                c[1] + sigma * rng.gauss(),
                c[2] + sigma * rng.gauss(),
            )
        })
        .collect()
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (dot.abs() / (na * nb)).min(1.0).acos().to_degrees()
}

/// Brute-force statistical outlier removal, written from PCL's definition: for every point, all
/// distances sorted by (squared distance, index), the first `mean_k + 1` taken, the first of them
/// skipped; mean and sample standard deviation of the mean distances; keep `<= threshold`.
fn brute_sor(pts: &[[f32; 3]], mean_k: usize, mul: f64) -> Vec<usize> {
    let means: Vec<f64> = pts
        .iter()
        .map(|&q| {
            let mut d: Vec<(f64, usize)> = pts
                .iter()
                .enumerate()
                .map(|(j, &p)| (dist2(q, p), j))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d[1..=mean_k].iter().map(|x| x.0.sqrt()).sum::<f64>() / mean_k as f64
        })
        .collect();
    let n = means.len() as f64;
    let mean = means.iter().sum::<f64>() / n;
    let var = means.iter().map(|m| (m - mean) * (m - mean)).sum::<f64>() / (n - 1.0);
    let thr = mean + mul * var.sqrt();
    (0..pts.len()).filter(|&i| means[i] <= thr).collect()
}

/// Connected components of the "squared distance < tolerance²" graph by union–find over all pairs.
fn brute_clusters(pts: &[[f32; 3]], tol: f64, min: usize, max: usize) -> Vec<Vec<usize>> {
    let n = pts.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            if dist2(pts[i], pts[j]) < tol * tol {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for i in 0..n {
        let r = find(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    let mut out: Vec<Vec<usize>> = groups
        .into_values()
        .filter(|g| g.len() >= min && g.len() <= max)
        .collect();
    out.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    out
}

// ---------------------------------------------------------------------------------------------
// Statistical outlier removal

#[test]
fn sor_removes_far_outliers_keeps_dense_blob() {
    let mut rng = Rng(11);
    let mut pts = blob(&mut rng, [0.0, 0.0, 1.0], 0.05, 2000);
    // 25 far outliers, 1–2 m from the blob, scattered through the cloud's order.
    let mut outlier_at = Vec::new();
    for _ in 0..25 {
        let dir = [rng.gauss(), rng.gauss(), rng.gauss()];
        let len = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let r = rng.uniform(1.0, 2.0);
        let at = rng.below(pts.len() + 1);
        pts.insert(
            at,
            p3(dir[0] / len * r, dir[1] / len * r, 1.0 + dir[2] / len * r),
        );
        for o in outlier_at.iter_mut() {
            if *o >= at {
                *o += 1;
            }
        }
        outlier_at.push(at);
    }
    let cloud = PointCloud::new(pts);
    let (out, kept) = remove_outliers(&cloud, &OutlierParams::default()).unwrap();
    assert!(
        outlier_at.iter().all(|o| !kept.contains(o)),
        "an outlier survived"
    );
    // The blob's own sparse tail may lose a few points, never most of them.
    assert!(
        kept.len() >= 1900,
        "kept {} of 2000 blob points",
        kept.len()
    );
    assert_eq!(out.len(), kept.len());
    assert!(kept.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(out, cloud.select(&kept));
}

#[test]
fn sor_equals_brute_force_definition() {
    let mut rng = Rng(5);
    for round in 0..12 {
        let n = 40 + rng.below(400);
        let mut pts: Vec<[f32; 3]> = Vec::with_capacity(n);
        for _ in 0..n {
            let p = match rng.below(6) {
                // exact duplicates (PCL skips the nearest, whichever twin it is)
                0 if !pts.is_empty() => pts[rng.below(pts.len())],
                // coarse grid: many exactly equal distances
                1 => p3(
                    rng.below(6) as f64 * 0.125,
                    rng.below(6) as f64 * 0.125,
                    0.0,
                ),
                // sparse far points
                2 => p3(
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(-3.0, 3.0),
                    rng.uniform(-3.0, 3.0),
                ),
                _ => p3(rng.gauss() * 0.2, rng.gauss() * 0.2, rng.gauss() * 0.2),
            };
            pts.push(p);
        }
        let mean_k = [1, 5, 10, 20][round % 4];
        let mul = [0.0, 0.5, 1.0, 2.0, -0.5][round % 5];
        let cloud = PointCloud::new(pts.clone());
        let (_, kept) = remove_outliers(
            &cloud,
            &OutlierParams {
                mean_k,
                std_dev_mul: mul,
            },
        )
        .unwrap();
        assert_eq!(
            kept,
            brute_sor(&pts, mean_k, mul),
            "round {round}: n={n} k={mean_k} mul={mul}"
        );
    }
}

/// PCL divides the variance of the mean distances by `n - 1` (the sample deviation). With
/// one neighbour, four pairs 1 apart and one pair 3 apart give eight distances of 1 and two of
/// 3: mean 1.4, sample deviation 0.843, population deviation 0.8. At a multiplier of 1.95 the
/// threshold is 3.04 with the sample deviation (all ten points kept) and 2.96 with the
/// population one (the far pair removed); the window is [1.897, 2) for these ten values.
#[test]
fn sor_uses_the_sample_deviation_as_pcl_does() {
    let mut pts = Vec::new();
    for (i, gap) in [1.0f32, 1.0, 1.0, 1.0, 3.0].iter().enumerate() {
        let x = 100.0 * i as f32;
        pts.push([x, 0.0, 0.0]);
        pts.push([x + gap, 0.0, 0.0]);
    }
    let cloud = PointCloud::new(pts);
    let p = OutlierParams {
        mean_k: 1,
        std_dev_mul: 1.95,
    };
    let (out, kept) = remove_outliers(&cloud, &p).unwrap();
    assert_eq!(kept, (0..10).collect::<Vec<_>>());
    assert_eq!(out.len(), 10);
    // Just below the window the far pair goes.
    let p = OutlierParams {
        mean_k: 1,
        std_dev_mul: 1.85,
    };
    assert_eq!(
        remove_outliers(&cloud, &p).unwrap().1,
        (0..8).collect::<Vec<_>>()
    );
}

#[test]
fn sor_needs_mean_k_plus_one_points() {
    let cloud = PointCloud::new(vec![[0.0, 0.0, 0.0]; 20]);
    assert!(remove_outliers(&cloud, &OutlierParams::default()).is_err());
    let cloud = PointCloud::new(vec![[0.0, 0.0, 0.0]; 21]);
    let (_, kept) = remove_outliers(&cloud, &OutlierParams::default()).unwrap();
    assert_eq!(kept.len(), 21);
}

// ---------------------------------------------------------------------------------------------
// RANSAC plane

/// A tilted noisy plane (3000 points, noise within ±4 mm) plus 1500 clutter points above and
/// below it. Returns the cloud, the true unit normal and d.
fn noisy_plane_scene(seed: u64) -> (PointCloud, [f64; 3], f64) {
    let mut rng = Rng(seed);
    // z = 0.1 x - 0.05 y + 0.3  <=>  0.1 x - 0.05 y - z + 0.3 = 0
    let raw: [f64; 3] = [0.1, -0.05, -1.0];
    let len = (raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2]).sqrt();
    let normal = raw.map(|c| c / len);
    let d = 0.3 / len;
    let mut pts = Vec::new();
    for _ in 0..3000 {
        let (x, y) = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        let off = rng.uniform(-0.004, 0.004);
        let z = 0.1 * x - 0.05 * y + 0.3;
        pts.push(p3(
            x + off * normal[0],
            y + off * normal[1],
            z + off * normal[2],
        ));
    }
    for _ in 0..1500 {
        let (x, y) = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        let z = 0.1 * x - 0.05 * y + 0.3 + rng.uniform(-1.0, 1.0);
        let at = rng.below(pts.len() + 1);
        pts.insert(at, p3(x, y, z));
    }
    (PointCloud::new(pts), normal, d)
}

fn dist_to(normal: [f64; 3], d: f64, p: [f32; 3]) -> f64 {
    (normal[0] * f64::from(p[0]) + normal[1] * f64::from(p[1]) + normal[2] * f64::from(p[2]) + d)
        .abs()
}

#[test]
fn ransac_finds_known_noisy_plane_among_clutter() {
    let (cloud, normal, d) = noisy_plane_scene(21);
    let p = PlaneParams::default();
    let m = ransac_plane(&cloud, &p).unwrap();
    let ang = angle_deg(m.normal, normal);
    assert!(ang < 0.3, "normal off by {ang}°");
    // The true-plane inliers: the 3000 plane points plus the clutter points that happen to lie
    // within 1 cm (about 1500 * 0.02 / 2 = 15 expected).
    let truth = cloud
        .points
        .iter()
        .filter(|&&q| dist_to(normal, d, q) <= p.threshold)
        .count();
    assert!((3000..3060).contains(&truth), "{truth}");
    let diff = m.inliers.len().abs_diff(truth);
    assert!(
        diff <= truth / 100,
        "inliers {} vs {truth} on the true plane",
        m.inliers.len()
    );
    // Canonical sign: largest component positive, so here the normal's z is positive.
    assert!(m.normal[2] > 0.0);
    assert!(m.inliers.windows(2).all(|w| w[0] < w[1]));
    for &i in &m.inliers {
        assert!(m.signed_distance(cloud.points[i]).abs() <= p.threshold);
    }
    // Same seed, same result, bit for bit; another seed, the same plane to within noise.
    assert_eq!(ransac_plane(&cloud, &p).unwrap(), m);
    let other = ransac_plane(&cloud, &PlaneParams { seed: 99, ..p }).unwrap();
    assert!(angle_deg(other.normal, m.normal) < 0.3);
    assert!(other.inliers.len().abs_diff(m.inliers.len()) <= truth / 100);
    // remove_indices leaves exactly the others, in order.
    let rest = remove_indices(&cloud, &m.inliers);
    assert_eq!(rest.len(), cloud.len() - m.inliers.len());
}

#[test]
fn ransac_respects_the_expected_normal() {
    let mut rng = Rng(3);
    let mut pts = Vec::new();
    // A floor z = 0 (4000 points) and a smaller wall x = 1.2 (1500 points), both noisy.
    for _ in 0..4000 {
        pts.push(p3(
            rng.uniform(0.0, 1.0),
            rng.uniform(0.0, 1.0),
            rng.uniform(-0.003, 0.003),
        ));
    }
    for _ in 0..1500 {
        pts.push(p3(
            1.2 + rng.uniform(-0.003, 0.003),
            rng.uniform(0.0, 1.0),
            rng.uniform(0.05, 1.0),
        ));
    }
    let cloud = PointCloud::new(pts);
    let floor = ransac_plane(&cloud, &PlaneParams::default()).unwrap();
    assert!(angle_deg(floor.normal, [0.0, 0.0, 1.0]) < 0.5);
    assert_eq!(floor.inliers, (0..4000).collect::<Vec<_>>());
    let wall_p = PlaneParams {
        expected_normal: Some([1.0, 0.05, 0.0]),
        angle_tolerance_deg: 10.0,
        ..PlaneParams::default()
    };
    let wall = ransac_plane(&cloud, &wall_p).unwrap();
    assert!(angle_deg(wall.normal, [1.0, 0.0, 0.0]) < 0.5);
    assert_eq!(wall.inliers, (4000..5500).collect::<Vec<_>>());
    assert!((wall.d + 1.2).abs() < 1e-3, "d = {}", wall.d);
    // Oriented to the opposite direction on request.
    let towards_origin = wall.with_sign_of([-1.0, 0.0, 0.0]);
    assert!(towards_origin.normal[0] < 0.0);
    assert!(towards_origin.signed_distance([0.0, 0.0, 0.0]) > 1.1);
}

// ---------------------------------------------------------------------------------------------
// Euclidean clusters

#[test]
fn clusters_separate_blobs_merge_chains_drop_small_and_large() {
    let mut rng = Rng(8);
    let mut pts = Vec::new();
    let mut label = Vec::new();
    // Three blobs 0.5 m apart (sigma 1 cm, so the gaps are many tolerances wide), of different
    // sizes, interleaved in the cloud's order.
    let centres = [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]];
    let sizes = [300, 200, 250];
    let mut left = sizes;
    while left.iter().any(|&l| l > 0) {
        let b = rng.below(3);
        if left[b] == 0 {
            continue;
        }
        left[b] -= 1;
        pts.extend(blob(&mut rng, centres[b], 0.01, 1));
        label.push(b);
    }
    // A 3 m chain with 3 cm steps (< 3.5 cm): one cluster however long.
    for i in 0..100 {
        pts.push(p3(-1.0, -1.0 + 0.03 * i as f64, 1.0));
        label.push(3);
    }
    // A chain with 4 cm steps: 40 singletons, all dropped by min_size.
    for i in 0..40 {
        pts.push(p3(2.0, -1.0 + 0.04 * i as f64, 1.0));
        label.push(4);
    }
    // A small blob (10 points) dropped by min_size; a dense blob of 6000 dropped by max_size.
    for q in blob(&mut rng, [-1.0, 1.0, 0.0], 0.005, 10) {
        pts.push(q);
        label.push(5);
    }
    for q in blob(&mut rng, [1.0, 1.0, 1.0], 0.02, 6000) {
        pts.push(q);
        label.push(6);
    }
    let cloud = PointCloud::new(pts.clone());
    let p = ClusterParams::default();
    let clusters = euclidean_clusters(&cloud, &p).unwrap();
    let sizes_got: Vec<usize> = clusters.iter().map(|c| c.len()).collect();
    assert_eq!(sizes_got, vec![300, 250, 200, 100]);
    for (c, want) in clusters.iter().zip([0, 2, 1, 3]) {
        assert!(c.iter().all(|&i| label[i] == want));
        assert!(c.windows(2).all(|w| w[0] < w[1]));
    }
    let c0 = centroid(&cloud, &clusters[0]);
    assert!(c0.iter().all(|v| v.abs() < 0.003), "{c0:?}");
    // Equal to the brute-force connected components, here and with looser limits.
    assert_eq!(
        clusters,
        brute_clusters(&pts, p.tolerance, p.min_size, p.max_size)
    );
    let loose = ClusterParams {
        tolerance: 0.02,
        min_size: 1,
        max_size: 100_000,
    };
    assert_eq!(
        euclidean_clusters(&cloud, &loose).unwrap(),
        brute_clusters(&pts, 0.02, 1, 100_000)
    );
}

#[test]
fn cluster_order_is_deterministic_on_ties() {
    // Four equal-size clusters, listed by smallest index; permuting the cloud permutes the
    // output consistently.
    let mut rng = Rng(13);
    let mut pts = Vec::new();
    for c in [
        [3.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
    ] {
        pts.extend(blob(&mut rng, c, 0.01, 50));
    }
    let cloud = PointCloud::new(pts.clone());
    let p = ClusterParams::default();
    let a = euclidean_clusters(&cloud, &p).unwrap();
    let firsts: Vec<usize> = a.iter().map(|c| c[0]).collect();
    assert_eq!(firsts, vec![0, 50, 100, 150]);
    assert_eq!(a, euclidean_clusters(&cloud, &p).unwrap());
    // Reverse the cloud: clusters come back in the new index order of their smallest element.
    let rev: Vec<[f32; 3]> = pts.iter().rev().copied().collect();
    let b = euclidean_clusters(&PointCloud::new(rev), &p).unwrap();
    let n = pts.len();
    let mut mapped: Vec<Vec<usize>> = a
        .iter()
        .map(|c| {
            let mut m: Vec<usize> = c.iter().map(|&i| n - 1 - i).collect();
            m.sort();
            m
        })
        .collect();
    mapped.sort_by_key(|c| c[0]);
    assert_eq!(b, mapped);
}

// ---------------------------------------------------------------------------------------------
// Real clouds against PCL (tests/data/clouds)

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/clouds")
        .join(name)
}

/// Minimal ASCII PLY reader (x, y, z of the vertex element), independent of the library's
/// reader so that these tests check the stages, not the I/O.
fn read_ascii_ply(name: &str) -> PointCloud {
    let text = std::fs::read_to_string(data(name)).unwrap();
    let mut lines = text.lines();
    let mut n = 0usize;
    let mut props: Vec<String> = Vec::new();
    let mut in_vertex = false;
    for l in lines.by_ref() {
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.as_slice() {
            ["format", f, ..] => assert_eq!(*f, "ascii"),
            ["element", "vertex", c] => {
                n = c.parse().unwrap();
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", _, name] if in_vertex => props.push(name.to_string()),
            ["end_header"] => break,
            _ => {}
        }
    }
    let col = |axis: &str| props.iter().position(|p| p == axis).unwrap();
    let (cx, cy, cz) = (col("x"), col("y"), col("z"));
    let points = lines
        .take(n)
        .map(|l| {
            let v: Vec<f32> = l
                .split_whitespace()
                .map(|t| t.parse::<f32>().unwrap())
                .collect();
            [v[cx], v[cy], v[cz]]
        })
        .collect::<Vec<_>>();
    assert_eq!(points.len(), n);
    PointCloud::new(points)
}

/// `# key: value` header lines and the data lines of an oracle file.
fn read_oracle(name: &str) -> (Vec<(String, String)>, Vec<String>) {
    let text = std::fs::read_to_string(data(name)).unwrap();
    let mut head = Vec::new();
    let mut body = Vec::new();
    for l in text.lines() {
        if let Some(h) = l.strip_prefix('#') {
            if let Some((k, v)) = h.split_once(':') {
                head.push((k.trim().to_string(), v.trim().to_string()));
            }
        } else if !l.trim().is_empty() {
            body.push(l.trim().to_string());
        }
    }
    (head, body)
}

fn header<'a>(head: &'a [(String, String)], key: &str) -> &'a str {
    &head.iter().find(|(k, _)| k == key).unwrap().1
}

#[test]
fn library_reader_agrees_with_test_reader() {
    for f in ["bunny.ply", "parasaurolophus_6700.ply", "scene.ply"] {
        let lib = aerograsp::formats::cloud::read_cloud(&data(f)).unwrap();
        assert_eq!(lib, read_ascii_ply(f), "{f}");
    }
}

#[test]
fn sor_matches_pcl_on_real_clouds() {
    for (ply, stem) in [
        ("bunny.ply", "bunny"),
        ("parasaurolophus_6700.ply", "parasaurolophus"),
    ] {
        let cloud = read_ascii_ply(ply);
        for (k, mul) in [(20usize, "2.0"), (10, "1.0")] {
            let (head, body) = read_oracle(&format!("sor_{stem}_k{k}_s{mul}.txt"));
            assert_eq!(
                header(&head, "input").parse::<usize>().unwrap(),
                cloud.len()
            );
            let pcl: Vec<usize> = body.iter().map(|l| l.parse().unwrap()).collect();
            assert_eq!(header(&head, "kept").parse::<usize>().unwrap(), pcl.len());
            let p = OutlierParams {
                mean_k: k,
                std_dev_mul: mul.parse().unwrap(),
            };
            let (_, kept) = remove_outliers(&cloud, &p).unwrap();
            // Exact agreement expected: PCL's f32 distances differ from ours by ~1e-7 relative,
            // which only matters for a point within that of the threshold.
            assert_eq!(kept, pcl, "{stem} k={k} mul={mul}");
        }
    }
}

fn pcl_plane() -> ([f64; 3], f64, Vec<usize>) {
    let (head, body) = read_oracle("scene_plane.txt");
    let c: Vec<f64> = header(&head, "plane")
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let len = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    let inl: Vec<usize> = body.iter().map(|l| l.parse().unwrap()).collect();
    assert_eq!(
        header(&head, "inliers").parse::<usize>().unwrap(),
        inl.len()
    );
    ([c[0] / len, c[1] / len, c[2] / len], c[3] / len, inl)
}

#[test]
fn plane_matches_pcl_on_scene() {
    let cloud = read_ascii_ply("scene.ply");
    let (n_pcl, d_pcl, inl_pcl) = pcl_plane();
    for seed in [1, 2, 3] {
        let p = PlaneParams {
            threshold: 0.01,
            iterations: 1000,
            seed,
            ..PlaneParams::default()
        };
        let m = ransac_plane(&cloud, &p).unwrap().with_sign_of(n_pcl);
        // README: normal within 0.01° of PCL's, inliers within 0.25 %, offset within 0.25 mm
        // (PCL's d is -0.82 mm, so a plane through the origin fails).
        let ang = angle_deg(m.normal, n_pcl);
        assert!(ang < 0.01, "seed {seed}: normal off PCL's by {ang}°");
        assert!(
            (m.d - d_pcl).abs() < 2.5e-4,
            "seed {seed}: d {} vs {d_pcl}",
            m.d
        );
        let diff = m.inliers.len().abs_diff(inl_pcl.len());
        assert!(
            diff * 400 <= inl_pcl.len(),
            "seed {seed}: {} inliers vs PCL's {}",
            m.inliers.len(),
            inl_pcl.len()
        );
        // The inlier sets differ only at the threshold's edge: at most 0.25 % of PCL's.
        assert!(symmetric_difference(&m.inliers, &inl_pcl) * 400 <= inl_pcl.len());
        eprintln!(
            "plane seed {seed}: angle {ang:.5}°, d {:.7} vs {d_pcl:.7}, inliers {} vs {} (symmetric difference {})",
            m.d,
            m.inliers.len(),
            inl_pcl.len(),
            symmetric_difference(&m.inliers, &inl_pcl)
        );
    }
}

fn symmetric_difference(a: &[usize], b: &[usize]) -> usize {
    let sa: std::collections::BTreeSet<_> = a.iter().collect();
    let sb: std::collections::BTreeSet<_> = b.iter().collect();
    sa.symmetric_difference(&sb).count()
}

/// PCL's clusters: (size, centroid) per line, sorted by size descending.
fn pcl_clusters(name: &str) -> Vec<(usize, [f64; 3])> {
    let (head, body) = read_oracle(name);
    let out: Vec<(usize, [f64; 3])> = body
        .iter()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            (v[0] as usize, [v[1], v[2], v[3]])
        })
        .collect();
    assert_eq!(
        header(&head, "clusters").parse::<usize>().unwrap(),
        out.len()
    );
    out
}

fn check_clusters(cloud: &PointCloud, tol: f64, pcl: &[(usize, [f64; 3])], exact: bool) {
    let p = ClusterParams {
        tolerance: tol,
        min_size: 15,
        max_size: 5000,
    };
    let got = euclidean_clusters(cloud, &p).unwrap();
    assert_eq!(got.len(), pcl.len(), "tol {tol}: cluster count");
    for (c, (size, cen)) in got.iter().zip(pcl) {
        let mine = centroid(cloud, c);
        let off =
            ((mine[0] - cen[0]).powi(2) + (mine[1] - cen[1]).powi(2) + (mine[2] - cen[2]).powi(2))
                .sqrt();
        eprintln!(
            "clusters tol {tol}: size {} vs {size}, centroid offset {:.3e} m",
            c.len(),
            off
        );
        if exact {
            assert_eq!(c.len(), *size, "tol {tol}");
            assert!(off < 1e-6, "tol {tol}: centroid off by {off} m");
        } else {
            assert!(
                c.len().abs_diff(*size) * 100 <= *size,
                "tol {tol}: {} vs {size}",
                c.len()
            );
            assert!(off < 1e-3, "tol {tol}: centroid off by {off} m");
        }
    }
}

#[test]
fn clusters_match_pcl_on_scene_without_pcl_plane() {
    // Same input as PCL's run: the scene minus PCL's own plane inliers.
    let cloud = read_ascii_ply("scene.ply");
    let (_, _, inl_pcl) = pcl_plane();
    let rest = remove_indices(&cloud, &inl_pcl);
    let (head, _) = read_oracle("scene_clusters_tol0.035.txt");
    assert!(header(&head, "input").contains(&format!("{} points", rest.len())));
    for tol in ["0.035", "0.02"] {
        let pcl = pcl_clusters(&format!("scene_clusters_tol{tol}.txt"));
        check_clusters(&rest, tol.parse().unwrap(), &pcl, true);
    }
}

#[test]
fn plane_then_clusters_pipeline_matches_pcl() {
    // Our own plane, then our clusters: sizes within 1 %, centroids within 1 mm of PCL's.
    let cloud = read_ascii_ply("scene.ply");
    let m = ransac_plane(&cloud, &PlaneParams::default()).unwrap();
    let rest = remove_indices(&cloud, &m.inliers);
    for tol in ["0.035", "0.02"] {
        let pcl = pcl_clusters(&format!("scene_clusters_tol{tol}.txt"));
        check_clusters(&rest, tol.parse().unwrap(), &pcl, false);
    }
}
