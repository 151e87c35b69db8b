//! The C ABI called from Rust as C calls it: results, error codes and messages for bad
//! arguments, NULLs and wrong states; strides and colour images.

use std::ffi::{c_char, CStr, CString};
use std::ptr::{null, null_mut};

use aerograsp_capi::*;
use aerograsp_sim::{Scenario, SimParams, Simulator};

fn last_error() -> Option<String> {
    let e = ag_last_error();
    // SAFETY: NULL or a NUL-terminated string valid until the next call on this thread.
    (!e.is_null()).then(|| unsafe { CStr::from_ptr(e) }.to_string_lossy().into_owned())
}

fn c(s: &str) -> CString {
    CString::new(s).expect("no NUL")
}

fn text(p: *const c_char) -> String {
    assert!(!p.is_null(), "NULL: {:?}", last_error());
    // SAFETY: non-NULL strings from the ABI are NUL-terminated.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// The simulator's camera `sensor.yaml` texts, left and right, and the size.
fn calibration() -> (CString, CString, u32, u32) {
    let sim = Simulator::new(&SimParams::new(Scenario::Laboratory)).expect("simulator");
    let [l, r] = sim.cameras();
    // Tests run on parallel threads: a folder of its own per call.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let yaml = |cam: &aerograsp::geometry::PinholeCamera| {
        let k = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("aerograsp-abi-{}-{k}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("sensor.yaml");
        aerograsp::formats::euroc::write_camera_yaml(&path, cam, 20.0, "test").expect("write yaml");
        let t = std::fs::read_to_string(&path).expect("read yaml");
        let _ = std::fs::remove_dir_all(&dir);
        c(&t)
    };
    (yaml(l), yaml(r), l.width, l.height)
}

fn new_cpu() -> *mut AgPipeline {
    // SAFETY: NULL config, a NUL-terminated backend.
    let p = unsafe { ag_pipeline_new(null(), c("cpu").as_ptr()) };
    assert!(!p.is_null(), "{:?}", last_error());
    p
}

fn calibrated() -> (*mut AgPipeline, u32, u32) {
    let (l, r, w, h) = calibration();
    let p = new_cpu();
    // SAFETY: a live pipeline and NUL-terminated texts.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), r.as_ptr()) },
        AG_OK,
        "{:?}",
        last_error()
    );
    (p, w, h)
}

#[test]
fn version_and_no_error_after_success() {
    assert_eq!(text(ag_version()), env!("CARGO_PKG_VERSION"));
    let p = new_cpu();
    assert_eq!(last_error(), None);
    // SAFETY: a live pipeline.
    assert_eq!(text(unsafe { ag_pipeline_backend(p) }), "cpu");
    // SAFETY: a live pipeline, freed once.
    unsafe { ag_pipeline_free(p) };
    // SAFETY: NULL is ignored.
    unsafe { ag_pipeline_free(null_mut()) };
}

#[test]
fn bad_configs_and_backends_give_null_and_a_message() {
    for (config, backend, wanted) in [
        (Some("[icp]\nmax_iteration = 3\n"), "cpu", "max_iteration"),
        (
            Some("[icp]\nmax_iterations = -3\n"),
            "cpu",
            "max_iterations",
        ),
        (Some("not toml ="), "cpu", "config"),
        (None, "tpu", "tpu"),
    ] {
        let config = config.map(c);
        let cfg = config.as_ref().map_or(null(), |s| s.as_ptr());
        // SAFETY: NUL-terminated strings or NULL.
        let p = unsafe { ag_pipeline_new(cfg, c(backend).as_ptr()) };
        assert!(p.is_null());
        let e = last_error().expect("a message");
        assert!(e.contains(wanted), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
    // A configuration that parses is taken.
    // SAFETY: as above.
    let p = unsafe { ag_pipeline_new(c("[icp]\nmax_iterations = 12\n").as_ptr(), null()) };
    assert!(!p.is_null(), "{:?}", last_error());
    // SAFETY: a live pipeline.
    unsafe { ag_pipeline_free(p) };
}

#[test]
fn pushes_need_a_calibration_first_and_it_cannot_change_after() {
    let p = new_cpu();
    let g = [0.0; 3];
    let a = [0.0, 0.0, 9.81];
    // SAFETY: a live pipeline, arrays of 3.
    assert_eq!(
        unsafe { ag_push_imu(p, 0, g.as_ptr(), a.as_ptr(), null()) },
        AG_ERR_STATE
    );
    assert!(last_error().expect("message").contains("calibration"));
    // SAFETY: a live pipeline.
    assert!(unsafe { ag_report_json(p) }.is_null());
    // Objects before anything: an empty list.
    // SAFETY: a live pipeline.
    let o = text(unsafe { ag_objects_json(p) });
    assert!(o.contains("\"objects\": []"), "{o}");
    let (l, r, _, _) = calibration();
    // Bad calibration texts.
    // SAFETY: a live pipeline, NUL-terminated texts or NULL.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), null()) },
        AG_ERR_NULL
    );
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), c("resolution: [1, 2]").as_ptr()) },
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("right sensor.yaml"));
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), r.as_ptr()) },
        AG_OK
    );
    // Twice before a push is fine.
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), r.as_ptr()) },
        AG_OK
    );
    // SAFETY: a live pipeline, arrays of 3.
    assert_eq!(
        unsafe { ag_push_imu(p, 0, g.as_ptr(), a.as_ptr(), null()) },
        AG_OK
    );
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_pipeline_set_calibration(p, l.as_ptr(), r.as_ptr()) },
        AG_ERR_STATE
    );
    // An IMU sample older than the previous one: refused, invalid.
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_push_imu(p, -1, g.as_ptr(), a.as_ptr(), null()) },
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("older"));
    // NULL vectors, non-finite numbers.
    // SAFETY: as above; NULL is checked.
    assert_eq!(
        unsafe { ag_push_imu(p, 1, null(), a.as_ptr(), null()) },
        AG_ERR_NULL
    );
    let nan = [f64::NAN, 0.0, 0.0];
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_push_imu(p, 1, nan.as_ptr(), a.as_ptr(), null()) },
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("gyro"));
    // The gyro ahead: taken in time order, refused out of order, non-finite, NULL or too many.
    let ts = [10i64, 20, 30];
    let gs = [0.1f64, 0.0, 0.0, 0.2, 0.0, 0.0, 0.3, 0.0, 0.0];
    // SAFETY: a live pipeline, 3 times and 9 doubles.
    assert_eq!(
        unsafe { ag_push_gyro_ahead(p, 3, ts.as_ptr(), gs.as_ptr()) },
        AG_OK
    );
    // SAFETY: n = 0 reads nothing.
    assert_eq!(unsafe { ag_push_gyro_ahead(p, 0, null(), null()) }, AG_OK);
    let back = [10i64, 30, 20];
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_push_gyro_ahead(p, 3, back.as_ptr(), gs.as_ptr()) },
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("before"));
    let mut bad = gs;
    bad[4] = f64::INFINITY;
    // SAFETY: as above.
    assert_eq!(
        unsafe { ag_push_gyro_ahead(p, 3, ts.as_ptr(), bad.as_ptr()) },
        AG_ERR_INVALID
    );
    // SAFETY: NULL is checked.
    assert_eq!(
        unsafe { ag_push_gyro_ahead(p, 3, null(), gs.as_ptr()) },
        AG_ERR_NULL
    );
    // SAFETY: the count is checked before anything is read.
    assert_eq!(
        unsafe { ag_push_gyro_ahead(p, AG_MAX_GYRO_AHEAD + 1, ts.as_ptr(), gs.as_ptr()) },
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("at most"));
    // SAFETY: a live pipeline.
    unsafe { ag_pipeline_free(p) };
    // A NULL pipeline.
    // SAFETY: NULL is checked.
    assert_eq!(
        unsafe { ag_push_imu(null_mut(), 0, g.as_ptr(), a.as_ptr(), null()) },
        AG_ERR_NULL
    );
    // SAFETY: NULL is checked.
    assert!(unsafe { ag_report_json(null()) }.is_null());
}

#[test]
fn bad_images_are_refused_and_change_nothing() {
    let (p, w, h) = calibrated();
    let img = vec![128u8; (w * h * 3) as usize];
    let push = |t: i64, data: *const u8, w: u32, h: u32, stride: u32, ch: u32| {
        // SAFETY: `data` holds at least `stride * (h - 1) + w * ch` bytes in every call below.
        unsafe { ag_push_stereo(p, t, t, data, data, w, h, stride, ch) }
    };
    assert_eq!(push(1, img.as_ptr(), w, h, w, 2), AG_ERR_INVALID);
    assert!(last_error().expect("message").contains("channels"));
    assert_eq!(push(1, img.as_ptr(), w, h, w - 1, 1), AG_ERR_INVALID);
    assert!(last_error().expect("message").contains("stride"));
    assert_eq!(push(1, img.as_ptr(), 0, h, w, 1), AG_ERR_INVALID);
    assert_eq!(push(1, null(), w, h, w, 1), AG_ERR_NULL);
    // Another size than the calibration's, refused before the buffer is read (a 4-byte
    // buffer would be overrun by a 100000 x 100000 image otherwise).
    assert_eq!(push(1, img.as_ptr(), w / 2, h, w, 1), AG_ERR_INVALID);
    let tiny = [0u8; 4];
    assert_eq!(
        push(1, tiny.as_ptr(), 100_000, 100_000, 100_000, 1),
        AG_ERR_INVALID
    );
    assert!(last_error().expect("message").contains("calibration"));
    // Nothing was processed.
    // SAFETY: a live pipeline.
    assert!(unsafe { ag_report_json(p) }.is_null());
    assert_eq!(
        push(1, img.as_ptr(), w, h, w, 1),
        AG_OK,
        "{:?}",
        last_error()
    );
    // SAFETY: a live pipeline.
    let r = text(unsafe { ag_report_json(p) });
    assert!(r.starts_with('{') && r.contains("\"frame\":0"), "{r}");
    // Not after the previous pair.
    assert_eq!(push(1, img.as_ptr(), w, h, w, 1), AG_ERR_INVALID);
    assert!(last_error().expect("message").contains("not after"));
    // SAFETY: a live pipeline.
    unsafe { ag_pipeline_free(p) };
}

/// An image laid out for the ABI from packed grey: bytes, stride, channels.
type Layout<'a> = dyn Fn(&[u8]) -> (Vec<u8>, u32, u32) + 'a;

/// A padded stride and RGB give what packed grey gives.
#[test]
fn strides_and_rgb_equal_packed_grey() {
    let sim = Simulator::new(&SimParams::new(Scenario::Laboratory)).expect("simulator");
    let opts = aerograsp_sim::RenderOptions::ideal();
    let (l, r) = (sim.render(0, 0.5, &opts), sim.render(1, 0.5, &opts));
    let (w, h) = (l.width(), l.height());
    let reports = |make: &Layout<'_>| {
        let (p, _, _) = calibrated();
        let (lb, stride, ch) = make(l.data());
        let (rb, _, _) = make(r.data());
        // SAFETY: buffers of `stride * h` bytes.
        let rc = unsafe { ag_push_stereo(p, 5, 6, lb.as_ptr(), rb.as_ptr(), w, h, stride, ch) };
        assert_eq!(rc, AG_OK, "{:?}", last_error());
        // SAFETY: a live pipeline.
        let t = text(unsafe { ag_report_json(p) });
        // SAFETY: a live pipeline.
        unsafe { ag_pipeline_free(p) };
        t
    };
    let packed = reports(&|g| (g.to_vec(), w, 1));
    assert!(packed.contains("\"corners\":"), "{packed}");
    let padded = reports(&|g| {
        let stride = w + 13;
        let mut v = vec![7u8; (stride * h) as usize];
        for y in 0..h as usize {
            v[y * stride as usize..][..w as usize]
                .copy_from_slice(&g[y * w as usize..][..w as usize]);
        }
        (v, stride, 1)
    });
    assert_eq!(padded, packed);
    // Grey as RGB (r = g = b) converts back to the same grey.
    let rgb = reports(&|g| (g.iter().flat_map(|&v| [v, v, v]).collect(), 3 * w, 3));
    assert_eq!(rgb, packed);
}

#[test]
fn threads_are_bounded() {
    let p = new_cpu();
    // SAFETY: a live pipeline.
    unsafe {
        assert_eq!(ag_pipeline_set_threads(p, 0), AG_ERR_INVALID);
        assert_eq!(
            ag_pipeline_set_threads(p, AG_MAX_THREADS + 1),
            AG_ERR_INVALID
        );
        assert_eq!(ag_pipeline_set_threads(p, 4), AG_OK);
        ag_pipeline_free(p);
    }
}

#[test]
fn image_loading_names_the_file() {
    let (mut w, mut h) = (0u32, 0u32);
    // SAFETY: a NUL-terminated path, writable sizes.
    let px = unsafe { ag_image_load_gray(c("/nonexistent/a.png").as_ptr(), &mut w, &mut h) };
    assert!(px.is_null());
    assert!(last_error()
        .expect("message")
        .contains("/nonexistent/a.png"));
    // SAFETY: NULL sizes are checked.
    let px = unsafe { ag_image_load_gray(c("x.png").as_ptr(), null_mut(), null_mut()) };
    assert!(px.is_null());
    let dir = std::env::temp_dir().join(format!("aerograsp-abi-img-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("g.png");
    let img = aerograsp::fallback::GrayImage::new(3, 2, vec![1, 2, 3, 4, 5, 6]).expect("image");
    aerograsp::formats::image::save_gray(&img, &path).expect("save");
    let cpath = c(path.to_str().expect("UTF-8 path"));
    // SAFETY: as above.
    let px = unsafe { ag_image_load_gray(cpath.as_ptr(), &mut w, &mut h) };
    assert!(!px.is_null(), "{:?}", last_error());
    assert_eq!((w, h), (3, 2));
    // SAFETY: 6 bytes from the loader.
    assert_eq!(
        unsafe { std::slice::from_raw_parts(px, 6) },
        [1, 2, 3, 4, 5, 6]
    );
    // SAFETY: from the loader with its size.
    unsafe { ag_image_free(px, w, h) };
    let _ = std::fs::remove_dir_all(&dir);
}
