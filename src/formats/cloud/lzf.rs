//! LZF decompression (Marc Lehmann's format, as PCL's `binary_compressed` uses it).

/// LZF decompression (liblzf's format, as PCL writes it) of `input` into exactly `expected`
/// bytes. Errors carry the offset in `input` and what is wrong.
pub(super) fn lzf_decompress(
    input: &[u8],
    expected: usize,
) -> std::result::Result<Vec<u8>, (usize, String)> {
    // A back-reference turns 3 input bytes into at most 264 output bytes.
    let mut out = Vec::with_capacity(expected.min(input.len().saturating_mul(88)));
    let mut ip = 0;
    while ip < input.len() {
        let at = ip;
        let ctrl = usize::from(input[ip]);
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let lit = input
                .get(ip..ip + len)
                .ok_or_else(|| (at, format!("literal run of {len} bytes passes the end")))?;
            if out.len() + len > expected {
                return Err((at, format!("output exceeds the declared {expected} bytes")));
            }
            out.extend_from_slice(lit);
            ip += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(
                    *input
                        .get(ip)
                        .ok_or_else(|| (at, "back-reference passes the end".to_string()))?,
                );
                ip += 1;
            }
            len += 2;
            let low = usize::from(
                *input
                    .get(ip)
                    .ok_or_else(|| (at, "back-reference passes the end".to_string()))?,
            );
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            let Some(from) = out.len().checked_sub(back) else {
                return Err((
                    at,
                    format!("back-reference {back} bytes before the start of the output"),
                ));
            };
            if out.len() + len > expected {
                return Err((at, format!("output exceeds the declared {expected} bytes")));
            }
            for k in from..from + len {
                let b = out.get(k).copied().unwrap_or_default();
                out.push(b);
            }
        }
    }
    if out.len() != expected {
        return Err((
            input.len(),
            format!("decompressed to {} bytes, expected {expected}", out.len()),
        ));
    }
    Ok(out)
}
