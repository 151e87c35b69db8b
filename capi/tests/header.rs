//! The committed `include/aerograsp.h` is what cbindgen makes of `src/lib.rs` now.
//!
//! After changing the ABI: `AEROGRASP_BLESS=1 cargo test -p aerograsp-capi --test header`
//! writes the header; commit it.

use std::path::Path;

#[test]
fn committed_header_is_current() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(root.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("src/lib.rs"))
        .generate()
        .expect("cbindgen generates the header");
    let mut fresh = Vec::new();
    bindings.write(&mut fresh);
    let fresh = String::from_utf8(fresh).expect("UTF-8 header");
    let path = root.join("include/aerograsp.h");
    if std::env::var_os("AEROGRASP_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("write the header");
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == fresh,
        "{} differs from a fresh cbindgen run; regenerate it with \
         AEROGRASP_BLESS=1 cargo test -p aerograsp-capi --test header",
        path.display()
    );
    // The functions of the issue, with their names.
    for name in [
        "AgPipeline *ag_pipeline_new(const char *config_toml, const char *backend);",
        "const char *ag_last_error(void);",
        "int ag_push_imu(AgPipeline *p,",
        "int ag_push_stereo(AgPipeline *p,",
        "const char *ag_report_json(const AgPipeline *p);",
        "void ag_pipeline_free(AgPipeline *p);",
    ] {
        assert!(fresh.contains(name), "the header lacks {name:?}");
    }
}
