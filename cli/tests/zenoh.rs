//! `run --publish` and `listen` as two processes on loopback (feature `zenoh`): every frame
//! arrives, in order, equal to its `frames.jsonl` line, and the objects after each frame, the
//! last equal to `objects.json`. Without the feature both say that it is missing.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_aerograsp"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-zenoh-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

fn simulate(dir: &std::path::Path) -> PathBuf {
    let rec = dir.join("rec");
    let s = bin()
        .args([
            "simulate",
            "--scenario",
            "laboratory",
            "--seconds",
            "2",
            "--out",
        ])
        .arg(&rec)
        .output()
        .expect("simulate");
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    rec
}

#[cfg(feature = "zenoh")]
#[test]
fn every_frame_published_arrives() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;

    let dir = tmp("loopback");
    let rec = simulate(&dir);
    // A free loopback port; the listener listens there, the publisher connects, no scouting.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let listen_cfg = dir.join("listen.json5");
    let publish_cfg = dir.join("publish.json5");
    std::fs::write(
        &listen_cfg,
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
                 scouting: {{ multicast: {{ enabled: false }} }} }}"#
        ),
    )
    .expect("config");
    std::fs::write(
        &publish_cfg,
        format!(
            r#"{{ mode: "peer", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
                 listen: {{ endpoints: [] }}, scouting: {{ multicast: {{ enabled: false }} }} }}"#
        ),
    )
    .expect("config");
    let frames = std::fs::read_to_string(rec.join("mav0/cam0/data.csv"))
        .expect("frames")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .count();
    assert!(frames >= 30);

    let mut listener = bin()
        .args([
            "listen",
            "--key",
            "aerograsp/test/**",
            "--timeout",
            "60",
            "--count",
        ])
        .arg((2 * frames).to_string())
        .arg("--zenoh-config")
        .arg(&listen_cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("listen");
    // Ready once it says so.
    let mut err = BufReader::new(listener.stderr.take().expect("stderr"));
    let mut line = String::new();
    err.read_line(&mut line).expect("listener's first line");
    assert!(line.contains("listening on aerograsp/test/**"), "{line}");

    let out = dir.join("out");
    let run = bin()
        .arg("run")
        .arg(&rec)
        .arg("--out")
        .arg(&out)
        .args(["--backend", "cpu", "--publish", "--robot", "test"])
        .args(["--wait-subscribers", "30", "--zenoh-config"])
        .arg(&publish_cfg)
        .output()
        .expect("run");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let got = listener.wait_with_output().expect("listener ends");
    assert!(got.status.success(), "listen failed");

    let samples: Vec<serde_json::Value> = String::from_utf8_lossy(&got.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON line per sample"))
        .collect();
    assert_eq!(samples.len(), 2 * frames);
    let want: Vec<serde_json::Value> = std::fs::read_to_string(out.join("frames.jsonl"))
        .expect("frames.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).expect("report"))
        .collect();
    assert_eq!(want.len(), frames);
    for (i, pair) in samples.chunks(2).enumerate() {
        assert_eq!(pair[0]["key"], "aerograsp/test/frame", "sample {}", 2 * i);
        assert_eq!(pair[0]["payload"], want[i], "frame {i}");
        assert_eq!(pair[1]["key"], "aerograsp/test/objects");
        assert_eq!(pair[1]["payload"]["frame"], "world");
    }
    let objects: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("objects.json")).expect("objects.json"),
    )
    .expect("objects");
    assert_eq!(samples[2 * frames - 1]["payload"], objects);
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(not(feature = "zenoh"))]
#[test]
fn without_the_feature_publish_and_listen_say_so() {
    let dir = tmp("missing");
    let rec = simulate(&dir);
    let run = bin()
        .arg("run")
        .arg(&rec)
        .arg("--out")
        .arg(dir.join("out"))
        .args(["--backend", "cpu", "--publish"])
        .output()
        .expect("run");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("zenoh") && err.contains("feature"), "{err}");
    // Nothing was written before the refusal.
    assert!(!dir.join("out/frames.jsonl").exists());
    let listen = bin()
        .args(["listen", "--count", "1"])
        .output()
        .expect("listen");
    assert!(!listen.status.success());
    assert!(String::from_utf8_lossy(&listen.stderr).contains("feature"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_robot_names_are_refused_before_anything_runs() {
    let out = bin()
        .args([
            "run",
            "/nonexistent",
            "--out",
            "/nonexistent/out",
            "--publish",
            "--robot",
            "a/b",
        ])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("robot"));
}
