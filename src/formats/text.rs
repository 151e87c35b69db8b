//! Text helpers of the formats: number formatting that round-trips, and a tolerant CSV row
//! reader (EuRoC's CSV files).

use std::path::Path;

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
            return Err(Error::parse(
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

/// Field `index` of `row` as a timestamp in nanoseconds, which must be later than `prev`: two
/// rows of one sensor at one time cannot both be a sample.
pub(crate) fn csv_time(
    path: &Path,
    row: &Row<'_>,
    index: usize,
    column: &str,
    prev: Option<i64>,
) -> Result<i64> {
    let text = row.fields[index];
    let t = text.parse::<i64>().map_err(|_| {
        Error::parse(
            path,
            row.line,
            format!("{column}: {text:?} is not an integer timestamp in nanoseconds"),
        )
    })?;
    match prev {
        Some(p) if t < p => Err(Error::parse(
            path,
            row.line,
            format!(
                "{column}: {t} is earlier than the previous row's {p}; rows must be sorted by time"
            ),
        )),
        Some(p) if t == p => Err(Error::parse(
            path,
            row.line,
            format!(
                "{column}: {t} repeats the previous row's; rows must be strictly after each other"
            ),
        )),
        _ => Ok(t),
    }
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
                return Err(Error::parse(
                    path,
                    row.line,
                    format!("{}: {text:?} is not a finite number", columns[i]),
                ))
            }
            Err(_) => {
                return Err(Error::parse(
                    path,
                    row.line,
                    format!("{}: {text:?} is not a number", columns[i]),
                ))
            }
        };
    }
    Ok(out)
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
}
