/* Replays a recording (EuRoC layout, as `aerograsp simulate` writes it) through the aerograsp
 * C ABI and prints the objects found, as objects.json, on stdout.
 *
 *   replay DATASET [--backend auto|cpu|gpu] [--frames N] [--config FILE] [--reports FILE]
 *
 * The frames are paired as `aerograsp run` pairs them (each left frame with the right frame
 * nearest in time, the earlier on a tie), the IMU samples up to a left frame are pushed before
 * its pair, and each sample takes the attitude of imu0/orientation.csv nearest in time within
 * 10 ms; the gyro readings past them, up to 50 ms after the pair's later capture, are given
 * ahead (ag_push_gyro_ahead), as `aerograsp run` gives them. So for the same recording and
 * configuration the objects equal `aerograsp run`'s objects.json and the reports its
 * frames.jsonl, byte for byte.
 *
 * Build (from the repository root, after `cargo build --release -p aerograsp-capi`):
 *   gcc -O2 -Icapi/include examples/c/replay.c target/release/libaerograsp_capi.a \
 *       -lm -lpthread -ldl -o replay
 */
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "aerograsp.h"

static int fail(const char *what) {
    const char *e = ag_last_error();
    fprintf(stderr, "replay: %s: %s\n", what, e ? e : "(no message)");
    return 1;
}

/* The whole file as a NUL-terminated string, or NULL (errno set). */
static char *read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, len = 0;
    char *buf = malloc(cap);
    while (buf) {
        size_t n = fread(buf + len, 1, cap - len - 1, f);
        len += n;
        if (len + 1 < cap) break;
        char *bigger = realloc(buf, cap * 2);
        if (!bigger) { free(buf); buf = NULL; break; }
        buf = bigger;
        cap *= 2;
    }
    int bad = ferror(f);
    fclose(f);
    if (!buf || bad) { free(buf); return NULL; }
    buf[len] = '\0';
    return buf;
}

static char *join(const char *a, const char *b) {
    size_t n = strlen(a) + strlen(b) + 2;
    char *s = malloc(n);
    if (s) snprintf(s, n, "%s/%s", a, b);
    return s;
}

/* A camera's frames: times and file names. */
typedef struct { int64_t t; char name[256]; } Frame;
typedef struct { Frame *v; size_t n; } Frames;

/* The IMU: time, gyro, accel. An attitude: time, w x y z. */
typedef struct { int64_t t; double gyro[3], accel[3]; } Imu;
typedef struct { int64_t t; double q[4]; } Attitude;

/* The lines of a CSV file that are not comments, each handed to `row`; -1 on a bad line. */
static int each_row(char *text, int (*row)(const char *line, void *out), void *out) {
    for (char *line = strtok(text, "\r\n"); line; line = strtok(NULL, "\r\n")) {
        if (line[0] == '#' || line[0] == '\0') continue;
        if (row(line, out) != 0) return -1;
    }
    return 0;
}

static int frame_row(const char *line, void *out) {
    Frames *f = out;
    Frame fr;
    long long t;
    if (sscanf(line, "%lld,%255s", &t, fr.name) != 2) return -1;
    fr.t = t;
    Frame *v = realloc(f->v, (f->n + 1) * sizeof *v);
    if (!v) return -1;
    f->v = v;
    f->v[f->n++] = fr;
    return 0;
}

typedef struct { Imu *v; size_t n; } Imus;
static int imu_row(const char *line, void *out) {
    Imus *s = out;
    Imu m;
    long long t;
    if (sscanf(line, "%lld,%lf,%lf,%lf,%lf,%lf,%lf", &t, &m.gyro[0], &m.gyro[1], &m.gyro[2],
               &m.accel[0], &m.accel[1], &m.accel[2]) != 7)
        return -1;
    m.t = t;
    Imu *v = realloc(s->v, (s->n + 1) * sizeof *v);
    if (!v) return -1;
    s->v = v;
    s->v[s->n++] = m;
    return 0;
}

typedef struct { Attitude *v; size_t n; } Attitudes;
static int attitude_row(const char *line, void *out) {
    Attitudes *s = out;
    Attitude a;
    long long t;
    if (sscanf(line, "%lld,%lf,%lf,%lf,%lf", &t, &a.q[0], &a.q[1], &a.q[2], &a.q[3]) != 5)
        return -1;
    a.t = t;
    Attitude *v = realloc(s->v, (s->n + 1) * sizeof *v);
    if (!v) return -1;
    s->v = v;
    s->v[s->n++] = a;
    return 0;
}

static int read_csv(const char *path, int (*row)(const char *, void *), void *out, int optional) {
    char *text = read_text(path);
    if (!text) {
        if (optional && errno == ENOENT) return 0;
        fprintf(stderr, "replay: %s: %s\n", path, strerror(errno));
        return -1;
    }
    int r = each_row(text, row, out);
    free(text);
    if (r != 0) fprintf(stderr, "replay: %s: a line does not parse\n", path);
    return r;
}

/* The right frame nearest to time t (the earlier on a tie, the first of equal times). */
static size_t nearest(const Frames *right, int64_t t, size_t *next) {
    while (*next < right->n && right->v[*next].t < t) (*next)++;
    size_t r;
    if (*next == 0) r = 0;
    else if (*next == right->n) r = *next - 1;
    else {
        int64_t before = t - right->v[*next - 1].t, after = right->v[*next].t - t;
        r = after < before ? *next : *next - 1;
    }
    while (r > 0 && right->v[r - 1].t == right->v[r].t) r--;
    return r;
}

static uint64_t gap(int64_t a, int64_t b) { return a > b ? (uint64_t)a - b : (uint64_t)b - a; }

int main(int argc, char **argv) {
    const char *dataset = NULL, *backend = "auto", *config_path = NULL, *reports_path = NULL;
    long frames = -1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--backend") && i + 1 < argc) backend = argv[++i];
        else if (!strcmp(argv[i], "--frames") && i + 1 < argc) frames = strtol(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--config") && i + 1 < argc) config_path = argv[++i];
        else if (!strcmp(argv[i], "--reports") && i + 1 < argc) reports_path = argv[++i];
        else if (argv[i][0] != '-' && !dataset) dataset = argv[i];
        else {
            fprintf(stderr, "usage: replay DATASET [--backend auto|cpu|gpu] [--frames N] "
                            "[--config FILE] [--reports FILE]\n");
            return 2;
        }
    }
    if (!dataset) {
        fprintf(stderr, "usage: replay DATASET [--backend B] [--frames N] [--config FILE] [--reports FILE]\n");
        return 2;
    }

    char *config = NULL;
    if (config_path && !(config = read_text(config_path))) {
        fprintf(stderr, "replay: %s: %s\n", config_path, strerror(errno));
        return 1;
    }
    AgPipeline *p = ag_pipeline_new(config, backend);
    free(config);
    if (!p) return fail("ag_pipeline_new");

    char *mav = join(dataset, "mav0");
    char *cam0 = join(mav, "cam0"), *cam1 = join(mav, "cam1"), *imu0 = join(mav, "imu0");
    char *p_l = join(cam0, "sensor.yaml"), *p_r = join(cam1, "sensor.yaml");
    char *p_i = join(imu0, "sensor.yaml");
    char *yl = read_text(p_l), *yr = read_text(p_r), *yi = read_text(p_i);
    if (!yl || !yr || !yi) {
        fprintf(stderr, "replay: %s: cannot read the sensor.yaml files\n", mav);
        return 1;
    }
    if (ag_pipeline_set_calibration(p, yl, yr) != AG_OK) return fail("calibration");
    if (ag_pipeline_set_imu_calibration(p, yi) != AG_OK) return fail("IMU calibration");
    free(yl); free(yr); free(yi);

    Frames left = {0}, right = {0};
    Imus imu = {0};
    Attitudes att = {0};
    char *c0 = join(cam0, "data.csv"), *c1 = join(cam1, "data.csv");
    char *ci = join(imu0, "data.csv"), *co = join(imu0, "orientation.csv");
    if (read_csv(c0, frame_row, &left, 0) || read_csv(c1, frame_row, &right, 0) ||
        read_csv(ci, imu_row, &imu, 0) || read_csv(co, attitude_row, &att, 1))
        return 1;

    FILE *reports = NULL;
    if (reports_path && !(reports = fopen(reports_path, "w"))) {
        fprintf(stderr, "replay: %s: %s\n", reports_path, strerror(errno));
        return 1;
    }
    char *d0 = join(cam0, "data"), *d1 = join(cam1, "data");
    size_t next_right = 0, next_imu = 0, j = 0, done = 0;
    size_t n = right.n == 0 ? 0 : left.n;
    if (frames >= 0 && (size_t)frames < n) n = (size_t)frames;
    for (size_t i = 0; i < n; i++) {
        size_t r = nearest(&right, left.v[i].t, &next_right);
        int64_t t_left = left.v[i].t, t_right = right.v[r].t;
        /* The IMU up to the left image, each sample with its attitude when one is near. */
        for (; next_imu < imu.n && imu.v[next_imu].t <= t_left; next_imu++) {
            const Imu *s = &imu.v[next_imu];
            while (j + 1 < att.n && att.v[j + 1].t <= s->t) j++;
            const double *q = NULL;
            uint64_t best = UINT64_MAX;
            for (size_t k = j; k < j + 2 && k < att.n; k++) {
                uint64_t g = gap(att.v[k].t, s->t);
                if (g < best) { best = g; q = att.v[k].q; }
            }
            if (best > 10000000) q = NULL;
            int rc = ag_push_imu(p, s->t, s->gyro, s->accel, q);
            /* A refused sample (out of order) changes nothing; anything else stops. */
            if (rc != AG_OK && rc != AG_ERR_INVALID) return fail("ag_push_imu");
        }
        /* The gyro ahead: the samples not pushed yet, up to 50 ms past the later capture. */
        {
            int64_t until = (t_left > t_right ? t_left : t_right) + 50000000;
            uint32_t k = 0;
            while (next_imu + k < imu.n && imu.v[next_imu + k].t <= until &&
                   k < AG_MAX_GYRO_AHEAD)
                k++;
            int64_t *ts = malloc(sizeof(int64_t) * (k ? k : 1));
            double *gs = malloc(sizeof(double) * 3 * (k ? k : 1));
            if (!ts || !gs) return fail("out of memory");
            for (uint32_t m = 0; m < k; m++) {
                ts[m] = imu.v[next_imu + m].t;
                memcpy(gs + 3 * m, imu.v[next_imu + m].gyro, sizeof(double) * 3);
            }
            int rc = ag_push_gyro_ahead(p, k, ts, gs);
            free(ts);
            free(gs);
            /* Refused readings (out of order) are not used; anything else stops. */
            if (rc != AG_OK && rc != AG_ERR_INVALID) return fail("ag_push_gyro_ahead");
        }
        char *fl = join(d0, left.v[i].name), *fr = join(d1, right.v[r].name);
        uint32_t w, h, w2, h2;
        uint8_t *l = ag_image_load_gray(fl, &w, &h);
        if (!l) return fail(fl);
        uint8_t *rr = ag_image_load_gray(fr, &w2, &h2);
        if (!rr) return fail(fr);
        if (w != w2 || h != h2) {
            fprintf(stderr, "replay: %s and %s differ in size\n", fl, fr);
            return 1;
        }
        if (ag_push_stereo(p, t_left, t_right, l, rr, w, h, w, 1) != AG_OK) return fail(fl);
        ag_image_free(l, w, h);
        ag_image_free(rr, w2, h2);
        free(fl); free(fr);
        if (reports) fprintf(reports, "%s\n", ag_report_json(p));
        done++;
    }
    if (reports && fclose(reports) != 0) {
        fprintf(stderr, "replay: %s: %s\n", reports_path, strerror(errno));
        return 1;
    }
    const char *objects = ag_objects_json(p);
    if (!objects) return fail("ag_objects_json");
    fputs(objects, stdout);
    fprintf(stderr, "replay: %zu pairs on %s, aerograsp %s\n", done, ag_pipeline_backend(p),
            ag_version());
    ag_pipeline_free(p);
    free(left.v); free(right.v); free(imu.v); free(att.v);
    free(mav); free(cam0); free(cam1); free(imu0); free(p_l); free(p_r); free(p_i);
    free(c0); free(c1); free(ci); free(co); free(d0); free(d1);
    return 0;
}
