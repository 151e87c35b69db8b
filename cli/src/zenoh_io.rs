//! `run --publish` and `listen`: frames and objects over Zenoh (feature `zenoh`).
//!
//! Key expressions, payloads JSON text (encoding `application/json`):
//! - `aerograsp/<robot>/frame`: each pair's `FrameReport`, the line `frames.jsonl` holds;
//! - `aerograsp/<robot>/objects`: after each pair, the candidates as `objects.json` holds them.

#[cfg(not(feature = "zenoh"))]
use std::path::Path;

use aerograsp::{Error, Result};

/// The key expression prefix of one robot.
pub fn robot_prefix(robot: &str) -> Result<String> {
    let ok = !robot.is_empty()
        && robot
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
    if !ok {
        return Err(Error::param(
            "robot",
            format!("{robot:?}: one key chunk of letters, digits, '_', '-' or '.'"),
        ));
    }
    Ok(format!("aerograsp/{robot}"))
}

#[cfg(feature = "zenoh")]
mod imp {
    use std::io::Write;
    use std::path::Path;
    use std::time::{Duration, Instant};

    use aerograsp::{Error, Result};
    use zenoh::bytes::Encoding;
    use zenoh::pubsub::Publisher;
    use zenoh::qos::CongestionControl;
    use zenoh::{Session, Wait};

    use crate::commands::run::FrameSink;

    fn external(e: impl std::fmt::Display) -> Error {
        Error::External {
            what: "zenoh",
            message: e.to_string(),
        }
    }

    fn open(config: Option<&Path>) -> Result<Session> {
        let config = match config {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| Error::file(p, e.to_string()))?,
            None => zenoh::Config::default(),
        };
        zenoh::open(config).wait().map_err(external)
    }

    /// The publishers of one robot.
    pub struct ZenohSink {
        frame: Publisher<'static>,
        objects: Publisher<'static>,
        session: Session,
    }

    impl ZenohSink {
        /// Opens a session (the config file's, else Zenoh's defaults: a peer that scouts by
        /// multicast) and declares the two publishers, reliable and blocking on congestion
        /// so that no frame is dropped. With `wait` > 0 it waits up to that long for a
        /// subscriber of both keys.
        pub fn open(config: Option<&Path>, prefix: &str, wait: f64) -> Result<ZenohSink> {
            let session = open(config)?;
            let declare = |suffix: &str| {
                session
                    .declare_publisher(format!("{prefix}/{suffix}"))
                    .encoding(Encoding::APPLICATION_JSON)
                    .congestion_control(CongestionControl::Block)
                    .wait()
                    .map_err(external)
            };
            let sink = ZenohSink {
                frame: declare("frame")?,
                objects: declare("objects")?,
                session: session.clone(),
            };
            let until = Instant::now() + Duration::from_secs_f64(wait.max(0.0));
            let matched = |p: &Publisher<'_>| {
                p.matching_status()
                    .wait()
                    .map(|m| m.matching())
                    .unwrap_or(false)
            };
            if wait > 0.0 {
                while !(matched(&sink.frame) && matched(&sink.objects)) {
                    if Instant::now() >= until {
                        eprintln!(
                            "aerograsp: warning: no subscriber of {prefix}/** after {wait} s; \
                             publishing anyway"
                        );
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            Ok(sink)
        }

        /// Closes the session once everything sent is on its way.
        pub fn close(self) -> Result<()> {
            drop(self.frame);
            drop(self.objects);
            self.session.close().wait().map_err(external)
        }
    }

    impl FrameSink for ZenohSink {
        fn frame(&mut self, report_line: &str, objects_json: &str) -> Result<()> {
            self.frame.put(report_line).wait().map_err(external)?;
            self.objects.put(objects_json).wait().map_err(external)
        }
    }

    /// Subscribes to `key` and prints one JSON line per sample, `{"key": K, "payload": P}` (P
    /// the payload's JSON, or its text when it is not JSON); stops after `count` samples, or
    /// with an error after `timeout` seconds without one.
    pub fn listen(
        key: &str,
        count: Option<usize>,
        config: Option<&Path>,
        timeout: Option<f64>,
    ) -> Result<()> {
        let session = open(config)?;
        let sub = session.declare_subscriber(key).wait().map_err(external)?;
        eprintln!("aerograsp: listening on {key}");
        let mut out = std::io::stdout().lock();
        let mut seen = 0usize;
        while count.is_none_or(|n| seen < n) {
            let sample = match timeout {
                Some(t) => match sub.recv_timeout(Duration::from_secs_f64(t)) {
                    Ok(Some(s)) => s,
                    Ok(None) => {
                        return Err(external(format!(
                            "no sample on {key} for {t} s ({seen} received)"
                        )))
                    }
                    Err(e) => return Err(external(e)),
                },
                None => sub.recv().map_err(external)?,
            };
            let text = sample.payload().try_to_string().map_err(external)?;
            let payload = serde_json::from_str::<serde_json::Value>(&text)
                .unwrap_or_else(|_| serde_json::Value::String(text.into_owned()));
            let line = serde_json::json!({
                "key": sample.key_expr().as_str(),
                "payload": payload,
            });
            writeln!(out, "{line}")
                .and_then(|()| out.flush())
                .map_err(|e| external(format!("stdout: {e}")))?;
            seen += 1;
        }
        drop(sub);
        session.close().wait().map_err(external)
    }
}

#[cfg(feature = "zenoh")]
pub use imp::{listen, ZenohSink};

#[cfg(not(feature = "zenoh"))]
fn missing() -> Error {
    Error::External {
        what: "zenoh",
        message: "this aerograsp was built without the `zenoh` feature \
                  (cargo build --release -p aerograsp-cli --features zenoh)"
            .into(),
    }
}

/// Without the `zenoh` feature: says so.
#[cfg(not(feature = "zenoh"))]
pub struct ZenohSink;

#[cfg(not(feature = "zenoh"))]
impl ZenohSink {
    /// Without the `zenoh` feature: an error saying so.
    pub fn open(_config: Option<&Path>, _prefix: &str, _wait: f64) -> Result<ZenohSink> {
        Err(missing())
    }

    /// Nothing to close.
    pub fn close(self) -> Result<()> {
        Ok(())
    }
}

#[cfg(not(feature = "zenoh"))]
impl crate::commands::run::FrameSink for ZenohSink {
    fn frame(&mut self, _report_line: &str, _objects_json: &str) -> Result<()> {
        Err(missing())
    }
}

/// Without the `zenoh` feature: an error saying so.
#[cfg(not(feature = "zenoh"))]
pub fn listen(
    _key: &str,
    _count: Option<usize>,
    _config: Option<&Path>,
    _timeout: Option<f64>,
) -> Result<()> {
    Err(missing())
}

#[cfg(test)]
mod tests {
    use super::robot_prefix;

    #[test]
    fn robot_names_are_one_key_chunk() {
        assert_eq!(robot_prefix("drone-1").unwrap(), "aerograsp/drone-1");
        for bad in ["", "a/b", "*", "**", "a b", "x$", "é"] {
            assert!(robot_prefix(bad).is_err(), "{bad:?}");
        }
    }
}
