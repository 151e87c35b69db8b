//! Text helpers for the EuRoC layout: number formatting, a tolerant CSV row reader and the small
//! YAML subset of EuRoC `sensor.yaml` files (top-level and nested `key: value`, flow lists that
//! may span lines, `#` comments).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4};

use crate::{Error, Result};

// ---------------------------------------------------------------------------------------------
// Numbers
// ---------------------------------------------------------------------------------------------

/// The shortest decimal text that parses back to exactly `v` (Rust's round-trip formatting),
/// with the exponent written the C / Python way so that YAML 1.1 readers (PyYAML) see a float:
/// `1.76187114e-05`, `1.0e+20`, `0.025`, `1.0`.
pub(crate) fn fmt_f64(v: f64) -> String {
    let s = format!("{v:?}");
    match s.split_once('e') {
        None => s,
        Some((mantissa, exp)) => {
            let mantissa = if mantissa.contains('.') {
                mantissa.to_string()
            } else {
                format!("{mantissa}.0")
            };
            let (sign, digits) = match exp.strip_prefix('-') {
                Some(d) => ('-', d),
                None => ('+', exp.trim_start_matches('+')),
            };
            format!("{mantissa}e{sign}{digits:0>2}")
        }
    }
}

/// Like [`fmt_f64`], but integral values print without a fraction (`rate_hz: 20`, as EuRoC).
pub(crate) fn fmt_rate(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v}")
    } else {
        fmt_f64(v)
    }
}

// ---------------------------------------------------------------------------------------------
// CSV
// ---------------------------------------------------------------------------------------------

/// One data row of a CSV file: its 1-based line number and its trimmed fields.
pub(crate) struct Row<'a> {
    pub line: usize,
    pub fields: Vec<&'a str>,
}

/// The data rows of a EuRoC-style CSV file whose columns are named `columns` (for messages).
///
/// Accepted: a UTF-8 byte order mark, LF or CRLF line ends, blank lines anywhere, header and
/// comment lines starting with `#` (with or without a space after it, after optional leading
/// spaces), a first line without `#` that names a `timestamp` column, fields separated by `,`
/// with any spaces around them, and one trailing comma.
pub(crate) fn csv_rows<'a>(path: &Path, text: &'a str, columns: &[&str]) -> Result<Vec<Row<'a>>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let mut fields: Vec<&str> = content.split(',').map(str::trim).collect();
        if rows.is_empty()
            && fields[0].parse::<i64>().is_err()
            && fields[0].to_ascii_lowercase().contains("timestamp")
        {
            // A header without '#'.
            continue;
        }
        if fields.len() == columns.len() + 1 && fields.last().is_some_and(|f| f.is_empty()) {
            fields.pop();
        }
        if fields.len() != columns.len() {
            return Err(Error::calib(
                path,
                line,
                format!(
                    "expected {} comma-separated fields ({}), got {}",
                    columns.len(),
                    columns.join(", "),
                    fields.len()
                ),
            ));
        }
        rows.push(Row { line, fields });
    }
    Ok(rows)
}

/// Field `index` of `row` as a timestamp in nanoseconds, which must not be smaller than `prev`.
pub(crate) fn csv_time(
    path: &Path,
    row: &Row<'_>,
    index: usize,
    column: &str,
    prev: Option<i64>,
) -> Result<i64> {
    let text = row.fields[index];
    let t = text.parse::<i64>().map_err(|_| {
        Error::calib(
            path,
            row.line,
            format!("{column}: {text:?} is not an integer timestamp in nanoseconds"),
        )
    })?;
    if let Some(p) = prev {
        if t < p {
            return Err(Error::calib(
                path,
                row.line,
                format!("{column}: {t} is earlier than the previous row's {p}; rows must be sorted by time"),
            ));
        }
    }
    Ok(t)
}

/// Fields `first..first + N` of `row` as finite numbers; `columns` names every column.
pub(crate) fn csv_numbers<const N: usize>(
    path: &Path,
    row: &Row<'_>,
    first: usize,
    columns: &[&str],
) -> Result<[f64; N]> {
    let mut out = [0.0; N];
    for (k, o) in out.iter_mut().enumerate() {
        let i = first + k;
        let text = row.fields[i];
        *o = match text.parse::<f64>() {
            Ok(v) if v.is_finite() => v,
            Ok(_) => {
                return Err(Error::calib(
                    path,
                    row.line,
                    format!("{}: {text:?} is not a finite number", columns[i]),
                ))
            }
            Err(_) => {
                return Err(Error::calib(
                    path,
                    row.line,
                    format!("{}: {text:?} is not a number", columns[i]),
                ))
            }
        };
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// YAML subset
// ---------------------------------------------------------------------------------------------

enum YamlValue {
    Scalar(String),
    /// Elements with the line each starts on.
    List(Vec<(String, usize)>),
}

/// A parsed `sensor.yaml`: keys of nested mappings are joined with `.` (`T_BS.data`).
pub(crate) struct Yaml<'a> {
    path: &'a Path,
    entries: HashMap<String, (YamlValue, usize)>,
}

/// `line` without its `#` comment (a `#` at the start or after white space, outside quotes).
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
    pub(crate) fn parse(path: &'a Path, text: &str) -> Result<Self> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut entries: HashMap<String, (YamlValue, usize)> = HashMap::new();
        let mut parents: Vec<(usize, String)> = Vec::new();
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
        while let Some((line, raw)) = lines.next() {
            let content = strip_comment(raw).trim_end();
            let trimmed = content.trim_start();
            if trimmed.is_empty()
                || trimmed.starts_with('%')
                || trimmed == "---"
                || trimmed == "..."
            {
                continue;
            }
            if trimmed.starts_with('-') && !trimmed.contains(':') {
                return Err(Error::calib(
                    path,
                    line,
                    "block sequences (- item) are not supported; use [a, b, ...]",
                ));
            }
            let indent = content.len() - trimmed.len();
            let Some((key, value)) = trimmed.split_once(':') else {
                return Err(Error::calib(
                    path,
                    line,
                    format!("expected key: value, got {trimmed:?}"),
                ));
            };
            let key = unquote(key);
            if key.is_empty() {
                return Err(Error::calib(path, line, "empty key before ':'"));
            }
            while parents.last().is_some_and(|(i, _)| *i >= indent) {
                parents.pop();
            }
            let full: String = parents
                .iter()
                .map(|(_, k)| k.as_str())
                .chain(std::iter::once(key))
                .collect::<Vec<_>>()
                .join(".");
            let value = value.trim();
            let parsed = if value.is_empty() {
                parents.push((indent, key.to_string()));
                continue;
            } else if let Some(rest) = value.strip_prefix('[') {
                YamlValue::List(parse_list(path, line, rest, &mut lines)?)
            } else {
                YamlValue::Scalar(unquote(value).to_string())
            };
            if let Some((_, first)) = entries.get(&full) {
                return Err(Error::calib(
                    path,
                    line,
                    format!("duplicate key {full} (first on line {first})"),
                ));
            }
            entries.insert(full, (parsed, line));
        }
        Ok(Yaml { path, entries })
    }

    /// The scalar `key` and its line, `None` when the key is absent.
    pub(crate) fn optional_scalar(&self, key: &str) -> Result<Option<(&str, usize)>> {
        match self.entries.get(key) {
            None => Ok(None),
            Some((YamlValue::Scalar(s), line)) if !s.is_empty() => Ok(Some((s.as_str(), *line))),
            Some((YamlValue::Scalar(_), line)) => Err(Error::calib(
                self.path,
                *line,
                format!("{key}: empty value"),
            )),
            Some((YamlValue::List(_), line)) => Err(Error::calib(
                self.path,
                *line,
                format!("{key}: expected a single value, got a list"),
            )),
        }
    }

    /// The finite number `key`, which must be `> 0` when `positive` and `>= 0` otherwise.
    pub(crate) fn number(&self, key: &str, positive: bool) -> Result<f64> {
        let (text, line) = self
            .optional_scalar(key)?
            .ok_or_else(|| Error::calib(self.path, 0, format!("missing key {key}")))?;
        let v = parse_number(self.path, line, key, text)?;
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

    /// The list `key` of exactly `N` finite numbers, and the line of the key.
    pub(crate) fn numbers<const N: usize>(&self, key: &str) -> Result<([f64; N], usize)> {
        let Some((value, line)) = self.entries.get(key) else {
            return Err(Error::calib(self.path, 0, format!("missing key {key}")));
        };
        let items = match value {
            YamlValue::List(items) if items.len() == N => items,
            YamlValue::List(items) => {
                return Err(Error::calib(
                    self.path,
                    *line,
                    format!("{key}: expected {N} values, got {}", items.len()),
                ))
            }
            YamlValue::Scalar(_) => {
                return Err(Error::calib(
                    self.path,
                    *line,
                    format!("{key}: expected a list of {N} values [a, b, ...]"),
                ))
            }
        };
        let mut out = [0.0; N];
        for (o, (text, item_line)) in out.iter_mut().zip(items) {
            *o = parse_number(self.path, *item_line, key, text)?;
        }
        Ok((out, *line))
    }

    /// `T_BS` (`rows: 4`, `cols: 4`, `data: [16 values, row-major]`): a rigid transform whose
    /// last row is `[0, 0, 0, 1]` and whose rotation block is orthonormal with determinant 1.
    pub(crate) fn t_bs(&self) -> Result<Matrix4<f64>> {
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
        let last_row = [t[(3, 0)], t[(3, 1)], t[(3, 2)], t[(3, 3)]];
        if last_row != [0.0, 0.0, 0.0, 1.0] {
            return Err(Error::calib(
                self.path,
                line,
                format!("T_BS.data: last row is {last_row:?}, expected [0, 0, 0, 1]"),
            ));
        }
        let r = t.fixed_view::<3, 3>(0, 0).into_owned();
        let orthogonality = (r * r.transpose() - Matrix3::identity()).abs().max();
        if orthogonality > 1e-6 || r.determinant() <= 0.0 {
            return Err(Error::calib(
                self.path,
                line,
                format!(
                    "T_BS.data: the upper-left 3x3 block is not a rotation (|R Rᵀ - I| = \
                     {orthogonality:.3e}, det = {:.6})",
                    r.determinant()
                ),
            ));
        }
        Ok(t)
    }
}

fn parse_number(path: &Path, line: usize, key: &str, text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(Error::calib(
            path,
            line,
            format!("{key}: {text:?} is not a finite number"),
        )),
        Err(_) => Err(Error::calib(
            path,
            line,
            format!("{key}: {text:?} is not a number"),
        )),
    }
}

/// The elements of a flow list whose text after `[` is `rest` (on line `start`), reading more
/// lines until `]`. Empty elements (a trailing comma) are ignored.
fn parse_list<'t>(
    path: &Path,
    start: usize,
    rest: &'t str,
    lines: &mut impl Iterator<Item = (usize, &'t str)>,
) -> Result<Vec<(String, usize)>> {
    let mut items = Vec::new();
    let mut text = rest;
    let mut line = start;
    loop {
        let (body, closed) = match text.split_once(']') {
            Some((body, tail)) => {
                if !tail.trim().is_empty() {
                    return Err(Error::calib(
                        path,
                        line,
                        format!("unexpected {:?} after the end of the list", tail.trim()),
                    ));
                }
                (body, true)
            }
            None => (text, false),
        };
        if body.contains('[') || body.contains('{') {
            return Err(Error::calib(
                path,
                line,
                "nested lists or mappings are not supported",
            ));
        }
        items.extend(
            body.split(',')
                .map(unquote)
                .filter(|t| !t.is_empty())
                .map(|t| (t.to_string(), line)),
        );
        if closed {
            return Ok(items);
        }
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
                ))
            }
        }
    }
}

/// The `T_BS:` block of a `sensor.yaml`, laid out as EuRoC's files are.
pub(crate) fn t_bs_block(m: &Matrix4<f64>) -> String {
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

    #[test]
    fn numbers_round_trip_and_look_like_euroc() {
        assert_eq!(fmt_f64(1.76187114e-05), "1.76187114e-05");
        assert_eq!(fmt_f64(1e-7), "1.0e-07");
        assert_eq!(fmt_f64(1e20), "1.0e+20");
        assert_eq!(fmt_f64(-2.5e-300), "-2.5e-300");
        assert_eq!(fmt_f64(0.0), "0.0");
        assert_eq!(fmt_f64(0.00019359), "0.00019359");
        assert_eq!(fmt_rate(20.0), "20");
        assert_eq!(fmt_rate(20.5), "20.5");
        for v in [
            0.1 + 0.2,
            5e-324,
            f64::MAX,
            -f64::MIN_POSITIVE,
            1.0 / 3.0,
            -0.0,
            123_456_789.123_456_79,
        ] {
            let back: f64 = fmt_f64(v).parse().unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v:?} -> {}", fmt_f64(v));
        }
    }

    #[test]
    fn yaml_subset() {
        let p = Path::new("s.yaml");
        let text = "%YAML:1.0\r\n# c\r\nrate_hz: 200 # x\r\nT_BS:\r\n  cols: 4\r\n  rows: 4\r\n  data: [1.0, 0.0, 0.0, 0.0,\r\n 0, 1, 0, 0,\r\n 0, 0, 1, 0, # y\r\n 0, 0, 0, 1]\r\ncomment: 'a # b'\r\n";
        let y = Yaml::parse(p, text).unwrap();
        assert_eq!(y.number("rate_hz", true).unwrap(), 200.0);
        assert_eq!(y.t_bs().unwrap(), Matrix4::identity());
        assert_eq!(y.optional_scalar("comment").unwrap().unwrap().0, "a # b");
        let err = Yaml::parse(p, "a: [1, 2\nb: 3\n")
            .err()
            .unwrap()
            .to_string();
        assert!(err.starts_with("s.yaml:1: list opened here"), "{err}");
        let err = Yaml::parse(p, "a: 1\na: 2\n").err().unwrap().to_string();
        assert!(err.starts_with("s.yaml:2: duplicate"), "{err}");
    }
}
