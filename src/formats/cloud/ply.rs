//! PLY: ASCII, binary little-endian and binary big-endian; the `x`, `y`, `z` of the `vertex`
//! element, everything else parsed and skipped.

use std::path::Path;

use super::*;

/// Reads a PLY file whatever its extension: the `x`, `y`, `z` of its `vertex` element.
pub fn read_ply(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_ply(&bytes, path)
}

/// Parses PLY bytes held in memory, like [`read_ply`]; `path` names them in errors.
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let mut lines = Lines::new(bytes);
    let header = parse_ply_header(&mut lines, path)?;
    let data_start = lines.pos;
    let points = match header.format {
        PlyFormat::Ascii => read_ply_ascii(&header, &mut lines, path)?,
        PlyFormat::BinaryLe => read_ply_binary(&header, bytes, data_start, false, path)?,
        PlyFormat::BinaryBe => read_ply_binary(&header, bytes, data_start, true, path)?,
    };
    Ok(PointCloud { points })
}

/// Writes `cloud` as binary little-endian PLY: one `vertex` element with `float x, y, z`.
pub fn write_ply(cloud: &PointCloud, path: &Path) -> Result<()> {
    write_binary(cloud, ply_header(cloud.len(), "binary_little_endian"), path)
}

/// Writes `cloud` as ASCII PLY: one `vertex` element with `float x, y, z`, each value written
/// with the fewest digits that read back to the same `f32`.
pub fn write_ply_ascii(cloud: &PointCloud, path: &Path) -> Result<()> {
    let mut out = ply_header(cloud.len(), "ascii");
    push_text_points(&mut out, cloud);
    write_atomic(path, out.as_bytes())
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PlyFormat {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Clone, Copy, Debug)]
enum PropKind {
    Scalar(Num),
    /// Count type, item type.
    List(Num, Num),
}

#[derive(Debug)]
struct PlyProp {
    name: String,
    kind: PropKind,
}

#[derive(Debug)]
struct PlyElement {
    name: String,
    count: u64,
    props: Vec<PlyProp>,
}

#[derive(Debug)]
struct PlyHeader {
    format: PlyFormat,
    elements: Vec<PlyElement>,
    /// Index of the `vertex` element.
    vertex: usize,
    /// Indices of the `x`, `y`, `z` properties among the vertex element's.
    xyz: [usize; 3],
}

fn ply_header(n: usize, format: &str) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment written by aerograsp\nelement vertex {n}\n\
         property float x\nproperty float y\nproperty float z\nend_header\n"
    )
}

fn parse_ply_header(lines: &mut Lines<'_>, path: &Path) -> Result<PlyHeader> {
    match lines.next_raw() {
        Some((_, first)) if first.trim_ascii() == b"ply" => {}
        _ => {
            return Err(line_err(
                path,
                1,
                "not a PLY file: the first line must be \"ply\"",
            ))
        }
    }
    let mut format = None;
    let mut elements: Vec<PlyElement> = Vec::new();
    let mut element_lines = Vec::new();
    let end_line = loop {
        let Some((n, text)) = lines.next_header(path, "end_header")? else {
            return Err(line_err(
                path,
                lines.eof_line(),
                "file ends in the header (no end_header line)",
            ));
        };
        let mut tok = text.split_ascii_whitespace();
        match tok.next() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                if format.is_some() {
                    return Err(line_err(path, n, "second format line"));
                }
                format = Some(match tok.next() {
                    Some("ascii") => PlyFormat::Ascii,
                    Some("binary_little_endian") => PlyFormat::BinaryLe,
                    Some("binary_big_endian") => PlyFormat::BinaryBe,
                    Some(other) => {
                        return Err(line_err(path, n, format!("unknown format \"{other}\"")))
                    }
                    None => return Err(line_err(path, n, "format line names no format")),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (tok.next(), tok.next()) else {
                    return Err(line_err(path, n, "element line needs a name and a count"));
                };
                let count = count
                    .parse::<u64>()
                    .map_err(|_| line_err(path, n, format!("bad element count \"{count}\"")))?;
                elements.push(PlyElement {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
                element_lines.push(n);
            }
            Some("property") => {
                let Some(element) = elements.last_mut() else {
                    return Err(line_err(path, n, "property before any element"));
                };
                let ty = |t: Option<&str>| -> Result<Num> {
                    match t {
                        Some(t) => Num::from_ply_name(t).ok_or_else(|| {
                            line_err(path, n, format!("unknown property type \"{t}\""))
                        }),
                        None => Err(line_err(path, n, "property line is incomplete")),
                    }
                };
                let first = tok.next();
                let kind = if first == Some("list") {
                    let count_ty = ty(tok.next())?;
                    if !count_ty.is_int() {
                        return Err(line_err(
                            path,
                            n,
                            format!("list count type {} is not an integer", count_ty.ply_name()),
                        ));
                    }
                    PropKind::List(count_ty, ty(tok.next())?)
                } else {
                    PropKind::Scalar(ty(first)?)
                };
                let Some(name) = tok.next() else {
                    return Err(line_err(path, n, "property has no name"));
                };
                element.props.push(PlyProp {
                    name: name.to_string(),
                    kind,
                });
            }
            Some("end_header") => break n,
            Some(other) => {
                return Err(line_err(
                    path,
                    n,
                    format!("unknown header keyword \"{other}\""),
                ))
            }
        }
    };
    let Some(format) = format else {
        return Err(line_err(path, end_line, "header has no format line"));
    };
    let Some(vertex) = elements.iter().position(|e| e.name == "vertex") else {
        return Err(line_err(
            path,
            end_line,
            "header declares no vertex element",
        ));
    };
    let vline = element_lines.get(vertex).copied().unwrap_or(end_line);
    let mut xyz = [0; 3];
    if let Some(element) = elements.get(vertex) {
        for (slot, axis) in xyz.iter_mut().zip(["x", "y", "z"]) {
            let Some(i) = element.props.iter().position(|p| p.name == axis) else {
                return Err(line_err(
                    path,
                    vline,
                    format!("element vertex has no property {axis}"),
                ));
            };
            if let Some(PlyProp {
                kind: PropKind::List(..),
                ..
            }) = element.props.get(i)
            {
                return Err(line_err(
                    path,
                    vline,
                    format!("property {axis} of element vertex is a list"),
                ));
            }
            *slot = i;
        }
    }
    Ok(PlyHeader {
        format,
        elements,
        vertex,
        xyz,
    })
}

/// For each property of `element`, the coordinate it holds (0, 1, 2) if it is the vertex's.
fn coordinate_slots(header: &PlyHeader, index: usize, element: &PlyElement) -> Vec<Option<usize>> {
    (0..element.props.len())
        .map(|p| {
            if index == header.vertex {
                header.xyz.iter().position(|&i| i == p)
            } else {
                None
            }
        })
        .collect()
}

/// How the header's last element reads in an error: "2 vertex elements".
fn last_element(header: &PlyHeader) -> String {
    header.elements.last().map_or_else(
        || "elements".to_string(),
        |e| format!("{} {} elements", e.count, e.name),
    )
}

fn read_ply_ascii(header: &PlyHeader, lines: &mut Lines<'_>, path: &Path) -> Result<Vec<[f32; 3]>> {
    let mut points = Vec::new();
    for (index, element) in header.elements.iter().enumerate() {
        if element.props.is_empty() {
            continue;
        }
        let is_vertex = index == header.vertex;
        let slots = coordinate_slots(header, index, element);
        if is_vertex {
            let avail = lines.bytes.len().saturating_sub(lines.pos);
            points.reserve(bounded_capacity(
                element.count,
                2 * element.props.len(),
                avail,
            ));
        }
        let name = &element.name;
        for i in 0..element.count {
            let Some((n, text)) = lines.next_data(path)? else {
                return Err(line_err(
                    path,
                    lines.eof_line(),
                    format!("file ends after {i} of {} {name} elements", element.count),
                ));
            };
            let mut tok = text.split_ascii_whitespace();
            let mut p = [0f32; 3];
            for (prop, slot) in element.props.iter().zip(&slots) {
                let pname = &prop.name;
                let Some(t) = tok.next() else {
                    return Err(line_err(
                        path,
                        n,
                        format!("{name} {i}: line ends before property {pname}"),
                    ));
                };
                match prop.kind {
                    PropKind::Scalar(ty) => {
                        if let Some(&s) = slot.as_ref() {
                            let v = ty.parse_f32(t).ok_or_else(|| {
                                line_err(
                                    path,
                                    n,
                                    format!(
                                        "{name} {i}: bad number \"{t}\" for {} property {pname}",
                                        ty.ply_name()
                                    ),
                                )
                            })?;
                            if let Some(c) = p.get_mut(s) {
                                *c = v;
                            }
                        }
                    }
                    PropKind::List(count_ty, _) => {
                        let len = count_ty
                            .parse_int(t)
                            .and_then(|v| u64::try_from(v).ok())
                            .ok_or_else(|| {
                                line_err(
                                    path,
                                    n,
                                    format!("{name} {i}: bad list count \"{t}\" for {pname}"),
                                )
                            })?;
                        for k in 0..len {
                            if tok.next().is_none() {
                                return Err(line_err(
                                    path,
                                    n,
                                    format!(
                                        "{name} {i}: line ends after {k} of {len} items of list {pname}"
                                    ),
                                ));
                            }
                        }
                    }
                }
            }
            if let Some(extra) = tok.next() {
                return Err(line_err(
                    path,
                    n,
                    format!("{name} {i}: unexpected value \"{extra}\" after the last property"),
                ));
            }
            if is_vertex {
                points.push(p);
            }
        }
    }
    check_text_end(lines, path, &last_element(header))?;
    Ok(points)
}

fn read_ply_binary(
    header: &PlyHeader,
    bytes: &[u8],
    data_start: usize,
    big: bool,
    path: &Path,
) -> Result<Vec<[f32; 3]>> {
    let mut points = Vec::new();
    let mut pos = data_start;
    for (index, element) in header.elements.iter().enumerate() {
        if element.props.is_empty() {
            continue;
        }
        let is_vertex = index == header.vertex;
        let name = &element.name;
        let count = element.count;
        let avail = bytes.len().saturating_sub(pos);
        let fixed: Option<usize> = element
            .props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(ty) => Some(ty.size()),
                PropKind::List(..) => None,
            })
            .sum();
        if let Some(stride) = fixed {
            // Every element has the same size: check the whole block at once.
            let need = u128::from(count) * stride as u128;
            if need > avail as u128 {
                return Err(byte_err(
                    path,
                    pos,
                    format!(
                        "truncated data: element {name} needs {need} bytes ({count} × {stride}), \
                         the file has {avail} left"
                    ),
                ));
            }
            let need = need as usize; // <= avail, so it fits
            let block = bytes.get(pos..pos + need).unwrap_or_default();
            if is_vertex {
                let mut offsets = [0usize; 3];
                let mut types = [Num::F32; 3];
                let mut off = 0;
                for (p, prop) in element.props.iter().enumerate() {
                    if let PropKind::Scalar(ty) = prop.kind {
                        if let Some(s) = header.xyz.iter().position(|&i| i == p) {
                            offsets[s] = off;
                            types[s] = ty;
                        }
                        off += ty.size();
                    }
                }
                points.reserve(need / stride.max(1));
                for (i, chunk) in block.chunks_exact(stride.max(1)).enumerate() {
                    let mut pt = [0f32; 3];
                    for s in 0..3 {
                        pt[s] = chunk
                            .get(offsets[s]..)
                            .and_then(|b| types[s].read_f32(b, big))
                            .ok_or_else(|| {
                                byte_err(path, pos + i * stride, "internal: vertex out of range")
                            })?;
                    }
                    points.push(pt);
                }
            }
            pos += need;
            continue;
        }
        // Elements with lists: walk them one by one.
        let slots = coordinate_slots(header, index, element);
        let min_size: usize = element
            .props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(ty) | PropKind::List(ty, _) => ty.size(),
            })
            .sum();
        if is_vertex {
            points.reserve(bounded_capacity(count, min_size, avail));
        }
        for i in 0..count {
            let mut pt = [0f32; 3];
            for (prop, slot) in element.props.iter().zip(&slots) {
                let pname = &prop.name;
                let truncated = |need: u128, at: usize| {
                    byte_err(
                        path,
                        at,
                        format!(
                            "truncated data: {name} {i} of {count}, property {pname} needs \
                             {need} bytes, the file has {} left",
                            bytes.len().saturating_sub(at)
                        ),
                    )
                };
                match prop.kind {
                    PropKind::Scalar(ty) => {
                        let b = bytes
                            .get(pos..pos + ty.size())
                            .ok_or_else(|| truncated(ty.size() as u128, pos))?;
                        if let Some(&s) = slot.as_ref() {
                            if let (Some(c), Some(v)) = (pt.get_mut(s), ty.read_f32(b, big)) {
                                *c = v;
                            }
                        }
                        pos += ty.size();
                    }
                    PropKind::List(count_ty, item_ty) => {
                        let b = bytes
                            .get(pos..pos + count_ty.size())
                            .ok_or_else(|| truncated(count_ty.size() as u128, pos))?;
                        let len = count_ty.read_int(b, big).unwrap_or(0);
                        if len < 0 {
                            return Err(byte_err(
                                path,
                                pos,
                                format!("{name} {i}: negative list count {len} for {pname}"),
                            ));
                        }
                        pos += count_ty.size();
                        let need = len as u128 * item_ty.size() as u128;
                        if need > bytes.len().saturating_sub(pos) as u128 {
                            return Err(truncated(need, pos));
                        }
                        pos += need as usize;
                    }
                }
            }
            if is_vertex {
                points.push(pt);
            }
        }
    }
    check_binary_end(bytes, pos, path, &last_element(header))?;
    Ok(points)
}
