//! PCD (PCL 1.x, headers v0.5 to v0.7): `DATA ascii`, `binary` and `binary_compressed`; the
//! `x`, `y`, `z` fields, every point kept as stored (NaN holes of organised clouds included;
//! [`PointCloud::retain_finite`] drops them).

use std::path::Path;

use super::lzf::lzf_decompress;
use super::*;

/// Reads a PCD file whatever its extension: its `x`, `y`, `z` fields, every point as stored.
pub fn read_pcd(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pcd(&bytes, path)
}

/// Parses PCD bytes held in memory, like [`read_pcd`]; `path` names them in errors.
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let mut lines = Lines::new(bytes);
    let header = parse_pcd_header(&mut lines, path)?;
    let data_start = lines.pos;
    let points = match header.data {
        PcdData::Ascii => read_pcd_ascii(&header, &mut lines, path)?,
        PcdData::Binary => read_pcd_binary(&header, bytes, data_start, path)?,
        PcdData::BinaryCompressed => read_pcd_compressed(&header, bytes, data_start, path)?,
    };
    Ok(PointCloud { points })
}

/// Writes `cloud` as PCD v0.7 `DATA binary` with fields `x y z` (`F4`), `HEIGHT 1`.
pub fn write_pcd(cloud: &PointCloud, path: &Path) -> Result<()> {
    write_binary(cloud, pcd_header(cloud.len(), "binary"), path)
}

/// Writes `cloud` as PCD v0.7 `DATA ascii` with fields `x y z` (`F4`), `HEIGHT 1`, each value
/// written with the fewest digits that read back to the same `f32` (NaN as `nan`).
pub fn write_pcd_ascii(cloud: &PointCloud, path: &Path) -> Result<()> {
    let mut out = pcd_header(cloud.len(), "ascii");
    push_text_points(&mut out, cloud);
    write_atomic(path, out.as_bytes())
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PcdData {
    Ascii,
    Binary,
    BinaryCompressed,
}

#[derive(Debug)]
struct PcdHeader {
    data: PcdData,
    points: u64,
    /// Per field: type and count.
    fields: Vec<(Num, u64)>,
    /// Indices of the x, y, z fields.
    xyz: [usize; 3],
}

impl PcdHeader {
    /// Bytes of one field of one point.
    fn field_size(&self, f: usize) -> u128 {
        self.fields
            .get(f)
            .map_or(0, |&(ty, count)| ty.size() as u128 * u128::from(count))
    }

    /// Bytes of one point, all fields.
    fn point_size(&self) -> u128 {
        (0..self.fields.len()).map(|f| self.field_size(f)).sum()
    }

    /// Bytes of the fields before field `f`, in one point.
    fn offset(&self, f: usize) -> u128 {
        (0..f).map(|g| self.field_size(g)).sum()
    }

    /// Types of x, y, z.
    fn xyz_types(&self) -> [Num; 3] {
        self.xyz
            .map(|f| self.fields.get(f).map_or(Num::F32, |&(ty, _)| ty))
    }
}

fn pcd_header(n: usize, data: &str) -> String {
    format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n\
         TYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n\
         DATA {data}\n"
    )
}

fn parse_pcd_header(lines: &mut Lines<'_>, path: &Path) -> Result<PcdHeader> {
    let mut names: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<usize>)> = None;
    let mut types: Option<(usize, Vec<char>)> = None;
    let mut counts: Option<(usize, Vec<u64>)> = None;
    let mut width: Option<(usize, u64)> = None;
    let mut height: Option<(usize, u64)> = None;
    let mut npoints: Option<(usize, u64)> = None;
    let mut seen_version = false;
    let mut seen_viewpoint = false;
    let (data_line, data) = loop {
        let Some((n, text)) = lines.next_header(path, "DATA")? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                "file ends in the header (no DATA line)",
            ));
        };
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut tok = text.split_ascii_whitespace();
        let key = tok.next().unwrap_or_default();
        let values: Vec<&str> = tok.collect();
        let dup = |seen: bool| {
            if seen {
                Err(line_err(path, n, format!("second {key} line")))
            } else {
                Ok(())
            }
        };
        let one_int = || -> Result<u64> {
            match values.as_slice() {
                [v] => v
                    .parse::<u64>()
                    .map_err(|_| line_err(path, n, format!("bad {key} \"{v}\""))),
                _ => Err(line_err(path, n, format!("{key} needs exactly one value"))),
            }
        };
        match key {
            "VERSION" => {
                dup(seen_version)?;
                seen_version = true;
            }
            "FIELDS" | "COLUMNS" => {
                dup(names.is_some())?;
                if values.is_empty() {
                    return Err(line_err(path, n, format!("{key} names no fields")));
                }
                names = Some((n, values.iter().map(|v| v.to_string()).collect()));
            }
            "SIZE" => {
                dup(sizes.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    match v.parse::<usize>() {
                        Ok(s @ (1 | 2 | 4 | 8)) => parsed.push(s),
                        Ok(s) => {
                            return Err(line_err(path, n, format!("SIZE {s} is not 1, 2, 4 or 8")))
                        }
                        Err(_) => return Err(line_err(path, n, format!("bad SIZE \"{v}\""))),
                    }
                }
                sizes = Some((n, parsed));
            }
            "TYPE" => {
                dup(types.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    match *v {
                        "F" | "f" => parsed.push('F'),
                        "I" | "i" => parsed.push('I'),
                        "U" | "u" => parsed.push('U'),
                        _ => {
                            return Err(line_err(
                                path,
                                n,
                                format!("unknown TYPE \"{v}\" (expected F, I or U)"),
                            ))
                        }
                    }
                }
                types = Some((n, parsed));
            }
            "COUNT" => {
                dup(counts.is_some())?;
                let mut parsed = Vec::with_capacity(values.len());
                for v in &values {
                    parsed.push(
                        v.parse::<u64>()
                            .map_err(|_| line_err(path, n, format!("bad COUNT \"{v}\"")))?,
                    );
                }
                counts = Some((n, parsed));
            }
            "WIDTH" => {
                dup(width.is_some())?;
                width = Some((n, one_int()?));
            }
            "HEIGHT" => {
                dup(height.is_some())?;
                height = Some((n, one_int()?));
            }
            "POINTS" => {
                dup(npoints.is_some())?;
                npoints = Some((n, one_int()?));
            }
            "VIEWPOINT" => {
                dup(seen_viewpoint)?;
                seen_viewpoint = true;
                if values.len() != 7 {
                    return Err(line_err(
                        path,
                        n,
                        format!("VIEWPOINT needs 7 values, found {}", values.len()),
                    ));
                }
                if let Some(v) = values.iter().find(|v| v.parse::<f64>().is_err()) {
                    return Err(line_err(path, n, format!("bad VIEWPOINT value \"{v}\"")));
                }
            }
            "DATA" => {
                let data = match values.as_slice() {
                    ["ascii"] => PcdData::Ascii,
                    ["binary"] => PcdData::Binary,
                    ["binary_compressed"] => PcdData::BinaryCompressed,
                    _ => {
                        return Err(line_err(
                            path,
                            n,
                            format!(
                                "unknown DATA \"{}\" (expected ascii, binary or binary_compressed)",
                                values.join(" ")
                            ),
                        ))
                    }
                };
                break (n, data);
            }
            other => {
                return Err(line_err(
                    path,
                    n,
                    format!("unknown header keyword \"{other}\""),
                ))
            }
        }
    };

    let Some((names_line, names)) = names else {
        return Err(line_err(path, data_line, "header has no FIELDS line"));
    };
    let nf = names.len();
    let check_len = |what: &str, line: usize, len: usize| {
        if len == nf {
            Ok(())
        } else {
            Err(line_err(
                path,
                line,
                format!("{what} has {len} values but FIELDS names {nf} fields"),
            ))
        }
    };
    // Files before v0.7 may lack SIZE, TYPE and COUNT: PCL then assumes F 4 1.
    let (size_line, sizes) = sizes.unwrap_or((data_line, vec![4; nf]));
    check_len("SIZE", size_line, sizes.len())?;
    let (type_line, types) = types.unwrap_or((data_line, vec!['F'; nf]));
    check_len("TYPE", type_line, types.len())?;
    let (count_line, counts) = counts.unwrap_or((data_line, vec![1; nf]));
    check_len("COUNT", count_line, counts.len())?;

    let mut fields = Vec::with_capacity(nf);
    for ((name, &size), (&ty, &count)) in names.iter().zip(&sizes).zip(types.iter().zip(&counts)) {
        let num = match (ty, size) {
            ('F', 4) => Num::F32,
            ('F', 8) => Num::F64,
            ('I', 1) => Num::I8,
            ('I', 2) => Num::I16,
            ('I', 4) => Num::I32,
            ('I', 8) => Num::I64,
            ('U', 1) => Num::U8,
            ('U', 2) => Num::U16,
            ('U', 4) => Num::U32,
            ('U', 8) => Num::U64,
            _ => {
                return Err(line_err(
                    path,
                    type_line,
                    format!("field {name}: TYPE {ty} with SIZE {size} is not supported"),
                ))
            }
        };
        fields.push((num, count));
    }
    let mut xyz = [0; 3];
    for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
        let Some(i) = names.iter().position(|f| f == axis) else {
            return Err(line_err(path, names_line, format!("no field {axis}")));
        };
        let count = counts.get(i).copied().unwrap_or(1);
        if count != 1 {
            return Err(line_err(
                path,
                count_line,
                format!("field {axis} has COUNT {count}, expected 1"),
            ));
        }
        *slot = i;
    }

    let points = match (npoints, width, height) {
        (Some((pline, p)), w, h) => {
            if let Some((_, w)) = w {
                let h = h.map_or(1, |(_, h)| h);
                if u128::from(w) * u128::from(h) != u128::from(p) {
                    return Err(line_err(
                        path,
                        pline,
                        format!("POINTS {p} is not WIDTH {w} × HEIGHT {h}"),
                    ));
                }
            }
            p
        }
        (None, Some((wline, w)), h) => {
            let h = h.map_or(1, |(_, h)| h);
            w.checked_mul(h)
                .ok_or_else(|| line_err(path, wline, format!("WIDTH {w} × HEIGHT {h} overflows")))?
        }
        (None, None, _) => {
            return Err(line_err(
                path,
                data_line,
                "header has neither POINTS nor WIDTH",
            ))
        }
    };
    Ok(PcdHeader {
        data,
        points,
        fields,
        xyz,
    })
}

fn read_pcd_ascii(header: &PcdHeader, lines: &mut Lines<'_>, path: &Path) -> Result<Vec<[f32; 3]>> {
    let per_point: u128 = header.fields.iter().map(|&(_, c)| u128::from(c)).sum();
    // Index of each coordinate's value among a line's values.
    let positions: [u128; 3] = header.xyz.map(|f| {
        header
            .fields
            .iter()
            .take(f)
            .map(|&(_, c)| u128::from(c))
            .sum()
    });
    let types = header.xyz_types();
    let avail = lines.bytes.len().saturating_sub(lines.pos);
    let min_line = usize::try_from(per_point.saturating_mul(2)).unwrap_or(usize::MAX);
    let mut points = Vec::with_capacity(bounded_capacity(header.points, min_line, avail));
    let total = header.points;
    for i in 0..total {
        let Some((n, text)) = lines.next_data(path)? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                format!("file ends after {i} of {total} points"),
            ));
        };
        let mut found: u128 = 0;
        let mut tokens = [""; 3];
        for (k, t) in text.split_ascii_whitespace().enumerate() {
            for (slot, &pos) in tokens.iter_mut().zip(&positions) {
                if k as u128 == pos {
                    *slot = t;
                }
            }
            found += 1;
        }
        if found != per_point {
            return Err(line_err(
                path,
                n,
                format!("point {i} has {found} values, the fields need {per_point}"),
            ));
        }
        let mut p = [0f32; 3];
        for ((c, t), (ty, axis)) in p
            .iter_mut()
            .zip(tokens)
            .zip(types.iter().zip(["x", "y", "z"]))
        {
            *c = ty.parse_f32(t).ok_or_else(|| {
                line_err(path, n, format!("point {i}: bad number \"{t}\" for {axis}"))
            })?;
        }
        points.push(p);
    }
    check_text_end(lines, path, &format!("{total} points"))?;
    Ok(points)
}

/// Checks that `avail` bytes hold `points` records of `size` bytes; returns the total.
fn check_block(
    path: &Path,
    at: usize,
    what: &str,
    points: u64,
    size: u128,
    avail: usize,
) -> Result<usize> {
    let need = u128::from(points) * size;
    if need > avail as u128 {
        return Err(byte_err(
            path,
            at,
            format!(
                "truncated {what}: expected {need} bytes ({points} points × {size} bytes), \
                 found {avail}"
            ),
        ));
    }
    Ok(need as usize) // <= avail
}

fn read_pcd_binary(
    header: &PcdHeader,
    bytes: &[u8],
    data_start: usize,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let avail = bytes.len().saturating_sub(data_start);
    let size = header.point_size();
    let need = check_block(path, data_start, "binary data", header.points, size, avail)?;
    let block = bytes.get(data_start..data_start + need).unwrap_or_default();
    let size = size as usize; // <= need or points == 0, both fit
    let offsets = header.xyz.map(|f| header.offset(f) as usize);
    let types = header.xyz_types();
    let mut points = Vec::with_capacity(need / size.max(1));
    for (i, chunk) in block.chunks_exact(size.max(1)).enumerate() {
        let mut p = [0f32; 3];
        for s in 0..3 {
            p[s] = chunk
                .get(offsets[s]..)
                .and_then(|b| types[s].read_f32(b, false))
                .ok_or_else(|| {
                    byte_err(path, data_start + i * size, "internal: field out of range")
                })?;
        }
        points.push(p);
    }
    check_binary_end(
        bytes,
        data_start + need,
        path,
        &format!("{} points", header.points),
    )?;
    Ok(points)
}

fn read_pcd_compressed(
    header: &PcdHeader,
    bytes: &[u8],
    data_start: usize,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let avail = bytes.len().saturating_sub(data_start);
    let sizes = bytes
        .get(data_start..data_start + 8)
        .and_then(|b| Some((arr::<4>(b)?, arr::<4>(b.get(4..)?)?)));
    let Some((compressed, uncompressed)) = sizes else {
        return Err(byte_err(
            path,
            data_start,
            format!("truncated binary_compressed data: expected an 8-byte size header, found {avail} bytes"),
        ));
    };
    let compressed = u32::from_le_bytes(compressed) as usize;
    let uncompressed = u32::from_le_bytes(uncompressed) as usize;
    let start = data_start + 8;
    let left = bytes.len().saturating_sub(start);
    if compressed > left {
        return Err(byte_err(
            path,
            start,
            format!(
                "truncated binary_compressed data: expected {compressed} compressed bytes, found \
                 {left}"
            ),
        ));
    }
    let size = header.point_size();
    let expected = u128::from(header.points) * size;
    if expected != uncompressed as u128 {
        return Err(byte_err(
            path,
            data_start + 4,
            format!(
                "uncompressed size {uncompressed} is not {} points × {size} bytes = {expected}",
                header.points
            ),
        ));
    }
    let input = bytes.get(start..start + compressed).unwrap_or_default();
    let data = lzf_decompress(input, uncompressed).map_err(|(at, message)| {
        byte_err(
            path,
            start + at,
            format!("bad binary_compressed data: {message}"),
        )
    })?;
    // Field-major: all points' first field, then all points' second field, …
    let n = usize::try_from(header.points).unwrap_or(0); // n × size = uncompressed fits
    let bases = header.xyz.map(|f| header.offset(f) as usize * n);
    let types = header.xyz_types();
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let mut p = [0f32; 3];
        for s in 0..3 {
            let at = bases[s] + i * types[s].size();
            p[s] = data
                .get(at..)
                .and_then(|b| types[s].read_f32(b, false))
                .ok_or_else(|| byte_err(path, start, "internal: field out of range"))?;
        }
        points.push(p);
    }
    Ok(points)
}
