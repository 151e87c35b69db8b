//! The one YAML reader of aerograsp: the subset that EuRoC / Kalibr `sensor.yaml` files use,
//! with typed access whose errors name the file and the 1-based line (0 for a missing key).
//!
//! Accepted: a UTF-8 byte order mark, `key: value` lines (a space after the colon, as YAML
//! requires), nested mappings by indentation (a `key:` with no value opens one; nested keys are
//! joined with `.`, as `T_BS.data`), flow lists `[a, b, ...]` that may span lines and may end
//! with a trailing comma, plain and quoted scalars, `#` comments (outside quotes), `%`
//! directives, `---` and `...`. Refused with a message: tabs in indentation, block sequences
//! (`- item`), flow mappings `{...}`, nested lists, empty list elements between commas, text
//! after a list's `]`, a list never closed (reported at the line that opened it), and duplicate
//! keys.
//!
//! Errors are [`Error::Calibration`]: every YAML file aerograsp reads is a sensor calibration.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Matrix4;

use crate::formats::{parse_f64, text::fmt_f64};
use crate::{Error, Result};

#[derive(Debug, Clone, PartialEq)]
enum Value {
    /// A plain or quoted scalar; empty for a key that opens a nested mapping.
    Scalar(String),
    /// A flow list `[a, b, ...]`, each element with its 1-based line.
    List(Vec<(String, usize)>),
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    value: Value,
    line: usize,
}

/// A parsed YAML file.
#[derive(Debug)]
pub struct Yaml<'a> {
    path: &'a Path,
    entries: HashMap<String, Entry>,
}

/// `line` without its `#` comment: a `#` at the start or after white space, outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '#' && prev_space => return &line[..i],
            None if c == '"' || c == '\'' => quote = Some(c),
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    line
}

fn unquote(s: &str) -> &str {
    let s = s.trim();
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q).and_then(|r| r.strip_suffix(q)) {
            return inner;
        }
    }
    s
}

impl<'a> Yaml<'a> {
    /// Parses `text`; `path` names the file in errors.
    pub fn parse(path: &'a Path, text: &str) -> Result<Self> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut entries: HashMap<String, Entry> = HashMap::new();
        let mut parents: Vec<(usize, String)> = Vec::new();
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        while let Some((line, raw)) = lines.next() {
            let content = strip_comment(raw).trim_end();
            let body = content.trim_start();
            if body.is_empty() {
                continue;
            }
            let indent_str = &content[..content.len() - body.len()];
            if indent_str.contains('\t') {
                return Err(Error::calib(
                    path,
                    line,
                    "tabs are not allowed in YAML indentation",
                ));
            }
            let indent = indent_str.len();
            if body.starts_with('%') || body == "---" || body == "..." {
                continue;
            }
            if body == "-" || body.starts_with("- ") {
                return Err(Error::calib(
                    path,
                    line,
                    "block sequences ('- item') are not supported; write a flow list [a, b, ...]",
                ));
            }
            let (key, value) = if let Some(k) = body.strip_suffix(':') {
                (k, "")
            } else if let Some((k, v)) = body.split_once(": ") {
                (k, v.trim())
            } else {
                return Err(Error::calib(
                    path,
                    line,
                    format!("expected 'key: value' (a space after ':'), got {body:?}"),
                ));
            };
            let key = unquote(key);
            if key.is_empty() {
                return Err(Error::calib(path, line, "empty key"));
            }
            while parents.last().is_some_and(|(i, _)| *i >= indent) {
                parents.pop();
            }
            let full = match parents.last() {
                Some((_, parent)) => format!("{parent}.{key}"),
                None => key.to_string(),
            };
            let value = if value.is_empty() {
                parents.push((indent, full.clone()));
                Value::Scalar(String::new())
            } else if let Some(rest) = value.strip_prefix('[') {
                Value::List(parse_list(path, line, rest, &mut lines)?)
            } else if value.starts_with('{') {
                return Err(Error::calib(
                    path,
                    line,
                    format!("{full}: flow mappings {{...}} are not supported"),
                ));
            } else {
                Value::Scalar(unquote(value).to_string())
            };
            if let Some(first) = entries.get(&full) {
                return Err(Error::calib(
                    path,
                    line,
                    format!("duplicate key {full} (first on line {})", first.line),
                ));
            }
            entries.insert(full, Entry { value, line });
        }
        Ok(Yaml { path, entries })
    }

    fn get(&self, key: &str) -> Result<&Entry> {
        self.entries
            .get(key)
            .ok_or_else(|| Error::calib(self.path, 0, format!("missing key {key}")))
    }

    /// The non-empty scalar `key` and its line.
    pub fn scalar(&self, key: &str) -> Result<(&str, usize)> {
        let entry = self.get(key)?;
        match &entry.value {
            Value::Scalar(s) if !s.is_empty() => Ok((s.as_str(), entry.line)),
            Value::Scalar(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: empty value"),
            )),
            Value::List(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected a single value, got a list"),
            )),
        }
    }

    /// The scalar `key` and its line, `None` when the key is absent.
    pub fn optional_scalar(&self, key: &str) -> Result<Option<(&str, usize)>> {
        if self.entries.contains_key(key) {
            self.scalar(key).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The list `key` of exactly `len` elements (each with its line), and the key's line.
    pub fn list(&self, key: &str, len: usize) -> Result<(&[(String, usize)], usize)> {
        let entry = self.get(key)?;
        match &entry.value {
            Value::List(items) if items.len() == len => Ok((items.as_slice(), entry.line)),
            Value::List(items) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected {len} values, got {}", items.len()),
            )),
            Value::Scalar(_) => Err(Error::calib(
                self.path,
                entry.line,
                format!("{key}: expected a list of {len} values [a, b, ...]"),
            )),
        }
    }

    /// The list `key` of exactly `N` finite numbers, and the key's line.
    pub fn numbers<const N: usize>(&self, key: &str) -> Result<([f64; N], usize)> {
        let (items, line) = self.list(key, N)?;
        let mut out = [0.0; N];
        for (o, (text, item_line)) in out.iter_mut().zip(items) {
            *o = parse_f64(self.path, *item_line, key, text)?;
        }
        Ok((out, line))
    }

    /// The finite number `key`, which must be `> 0` when `positive` and `>= 0` otherwise.
    pub fn number(&self, key: &str, positive: bool) -> Result<f64> {
        let (text, line) = self.scalar(key)?;
        let v = parse_f64(self.path, line, key, text)?;
        if (positive && v <= 0.0) || v < 0.0 {
            let what = if positive { "positive" } else { "non-negative" };
            return Err(Error::calib(
                self.path,
                line,
                format!("{key} must be {what}, got {v}"),
            ));
        }
        Ok(v)
    }

    /// The `sensor_type` check: absent, or equal to `expected`.
    pub fn sensor_type(&self, expected: &str) -> Result<()> {
        if let Some((sensor_type, line)) = self.optional_scalar("sensor_type")? {
            if sensor_type != expected {
                return Err(Error::calib(
                    self.path,
                    line,
                    format!("sensor_type is {sensor_type:?}, expected \"{expected}\""),
                ));
            }
        }
        Ok(())
    }

    /// `T_BS` (`rows: 4`, `cols: 4`, `data: [16 values, row-major]`): a rigid transform whose
    /// last row is `[0, 0, 0, 1]` and whose rotation block is orthonormal with determinant 1.
    pub fn t_bs(&self) -> Result<Matrix4<f64>> {
        for key in ["T_BS.rows", "T_BS.cols"] {
            if let Some((v, line)) = self.optional_scalar(key)? {
                if v != "4" {
                    return Err(Error::calib(
                        self.path,
                        line,
                        format!("{key} is {v}, expected 4"),
                    ));
                }
            }
        }
        let (data, line) = self.numbers::<16>("T_BS.data")?;
        let t = Matrix4::from_row_slice(&data);
        if let Some(why) =
            crate::geometry::rigid::not_rigid(&t, crate::geometry::rigid::RIGID_CALIBRATION)
        {
            return Err(Error::calib(self.path, line, format!("T_BS.data: {why}")));
        }
        Ok(t)
    }
}

/// The elements of a flow list whose text after `[` is `rest` (on line `start`), reading more
/// lines until `]`. A trailing comma is accepted; an empty element between commas is not.
fn parse_list<'t>(
    path: &Path,
    start: usize,
    rest: &'t str,
    lines: &mut impl Iterator<Item = (usize, &'t str)>,
) -> Result<Vec<(String, usize)>> {
    let mut items: Vec<(String, usize)> = Vec::new();
    let mut token = String::new();
    let mut token_line = start;
    let mut after_comma = false;
    let mut text = strip_comment(rest);
    let mut line = start;
    loop {
        for (i, c) in text.char_indices() {
            match c {
                ',' => {
                    let t = token.trim();
                    if t.is_empty() {
                        return Err(Error::calib(path, line, "empty element in list"));
                    }
                    items.push((unquote(t).to_string(), token_line));
                    token.clear();
                    after_comma = true;
                }
                ']' => {
                    let t = token.trim();
                    if !t.is_empty() {
                        items.push((unquote(t).to_string(), token_line));
                    } else if after_comma && items.is_empty() {
                        return Err(Error::calib(path, line, "empty element in list"));
                    }
                    let tail = text[i + 1..].trim();
                    if !tail.is_empty() {
                        return Err(Error::calib(
                            path,
                            line,
                            format!("unexpected {tail:?} after the end of the list"),
                        ));
                    }
                    return Ok(items);
                }
                '[' | '{' => {
                    let mut message = String::from("nested lists or mappings are not supported");
                    if line != start {
                        message +=
                            &format!(" (is the list opened on line {start} missing its ']'?)");
                    }
                    return Err(Error::calib(path, line, message));
                }
                _ => {
                    if token.trim().is_empty() && !c.is_whitespace() {
                        token_line = line;
                    }
                    token.push(c);
                }
            }
        }
        token.push(' ');
        match lines.next() {
            Some((n, l)) => {
                line = n;
                text = strip_comment(l);
            }
            None => {
                return Err(Error::calib(
                    path,
                    start,
                    "list opened here is never closed with ']'",
                ));
            }
        }
    }
}

/// The `T_BS:` block of a `sensor.yaml`, laid out as EuRoC's files are.
pub fn t_bs_block(m: &Matrix4<f64>) -> String {
    let mut s = String::from("T_BS:\n  cols: 4\n  rows: 4\n  data: [");
    for r in 0..4 {
        let row: Vec<String> = (0..4).map(|c| fmt_f64(m[(r, c)])).collect();
        if r > 0 {
            // Continuation lines align the digits under the first row's, as EuRoC does.
            s += if row[0].starts_with('-') {
                "        "
            } else {
                "         "
            };
        }
        s += &row.join(", ");
        s += if r < 3 { ",\n" } else { "]\n" };
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.yaml")
    }

    fn value(y: &Yaml<'_>, key: &str) -> Value {
        y.entries[key].value.clone()
    }

    #[test]
    fn parses_nested_lists_and_comments() {
        let text = "%YAML:1.0\n---\n# header\na: 1 # one\nm:\n  b: x\n  l: [1, 2,\n      3] # c\nc: 'q' \nd: [a,\n  b,\n]\n";
        let doc = Yaml::parse(p(), text).unwrap();
        assert_eq!(value(&doc, "a"), Value::Scalar("1".into()));
        assert_eq!(value(&doc, "m.b"), Value::Scalar("x".into()));
        assert_eq!(
            value(&doc, "m.l"),
            Value::List(vec![("1".into(), 7), ("2".into(), 7), ("3".into(), 8)])
        );
        assert_eq!(doc.entries["m.l"].line, 7);
        assert_eq!(value(&doc, "c"), Value::Scalar("q".into()));
        assert_eq!(
            value(&doc, "d"),
            Value::List(vec![("a".into(), 10), ("b".into(), 11)])
        );
    }

    #[test]
    fn euroc_file_with_bom_crlf_and_a_quoted_hash() {
        let text = "\u{feff}%YAML:1.0\r\n# c\r\nrate_hz: 200 # x\r\nT_BS:\r\n  cols: 4\r\n  rows: 4\r\n  data: [1.0, 0.0, 0.0, 0.0,\r\n 0, 1, 0, 0,\r\n 0, 0, 1, 0, # y\r\n 0, 0, 0, 1]\r\ncomment: 'a # b'\r\n";
        let y = Yaml::parse(p(), text).unwrap();
        assert_eq!(y.number("rate_hz", true).unwrap(), 200.0);
        assert_eq!(y.t_bs().unwrap(), Matrix4::identity());
        assert_eq!(y.optional_scalar("comment").unwrap().unwrap().0, "a # b");
        assert_eq!(y.optional_scalar("absent").unwrap(), None);
    }

    #[test]
    fn errors_name_the_line() {
        let cases = [
            ("a: 1\na: 2\n", 2, "duplicate"),
            ("a: [1, 2\nb: 3\n", 1, "never closed"),
            ("a: 1\n  - x\n", 2, "block sequences"),
            ("a: [1, , 2]\n", 1, "empty element"),
            ("a: [1, [2]]\n", 1, "nested"),
            ("just text\n", 1, "key: value"),
            ("a:1\n", 1, "a space after ':'"),
            ("a: [1] x\n", 1, "after the end"),
            ("a: {b: 1}\n", 1, "flow mappings"),
            ("m:\n\tb: 1\n", 2, "tabs"),
            (": 1\n", 1, "empty key"),
        ];
        for (text, line, what) in cases {
            let err = Yaml::parse(p(), text).unwrap_err().to_string();
            assert!(
                err.starts_with(&format!("test.yaml:{line}: ")),
                "{text:?}: {err}"
            );
            assert!(err.contains(what), "{text:?}: {err}");
        }
    }

    #[test]
    fn typed_access_checks_values() {
        let y = Yaml::parse(p(), "n: -1\ns: x\nl: [1, 2]\ne:\nsensor_type: camera\n").unwrap();
        let err = |r: Result<()>| r.unwrap_err().to_string();
        assert!(err(y.number("n", false).map(drop)).contains("non-negative"));
        assert!(err(y.number("s", true).map(drop)).contains("not a number"));
        assert!(err(y.scalar("l").map(drop)).contains("got a list"));
        assert!(err(y.scalar("e").map(drop)).contains("empty value"));
        assert!(err(y.numbers::<3>("l").map(drop)).contains("expected 3 values"));
        assert!(err(y.scalar("zz").map(drop)).starts_with("test.yaml: missing key zz"));
        assert!(y.sensor_type("camera").is_ok());
        assert!(err(y.sensor_type("imu")).contains("expected \"imu\""));
    }
}
