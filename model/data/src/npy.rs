//! NumPy `.npy` files (format versions 1 to 3): float16/32/64, either byte order, C or
//! Fortran order; the optical flow files `flow_NNN.npy` of the dataset, `[2,H,W]` or `[H,W,2]`.

use std::path::Path;

use crate::{DataError, FlowField};

/// A decoded `.npy` array: its shape and its values as f32 in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Element types the writer can produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NpyDtype {
    F16,
    F32,
}

fn bad(path: &Path, what: impl Into<String>) -> DataError {
    DataError::Format {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Parses `.npy` bytes; `path` only names the file in errors.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<NpyArray, DataError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(path, "not a .npy file (bad magic)"));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad(path, "truncated .npy header"));
            }
            (
                u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
                12,
            )
        }
        v => return Err(bad(path, format!("unsupported .npy version {v}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or_else(|| bad(path, "truncated .npy header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad(path, ".npy header is not text"))?;
    let descr =
        header_field(header, "descr").ok_or_else(|| bad(path, ".npy header has no 'descr'"))?;
    let descr = descr.trim().trim_matches(|c| c == '\'' || c == '"');
    let fortran = header_field(header, "fortran_order")
        .ok_or_else(|| bad(path, ".npy header has no 'fortran_order'"))?;
    let fortran = fortran.trim().starts_with("True");
    let shape_text =
        header_field(header, "shape").ok_or_else(|| bad(path, ".npy header has no 'shape'"))?;
    let shape: Vec<usize> = shape_text
        .trim()
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad(path, format!("bad .npy shape {shape_text:?}")))?;
    let (big_endian, code) = match descr.as_bytes().first() {
        Some(b'<') | Some(b'|') | Some(b'=') => (false, &descr[1..]),
        Some(b'>') => (true, &descr[1..]),
        _ => (false, descr),
    };
    let itemsize = match code {
        "f2" => 2,
        "f4" => 4,
        "f8" => 8,
        _ => {
            return Err(bad(
                path,
                format!("unsupported .npy dtype {descr:?} (float16/32/64 only)"),
            ))
        }
    };
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(path, "array too large"))?;
    let body = &bytes[start + header_len..];
    let need = count
        .checked_mul(itemsize)
        .ok_or_else(|| bad(path, "array too large"))?;
    if body.len() < need {
        return Err(bad(
            path,
            format!(
                "truncated: shape {shape:?} needs {need} data bytes, file has {}",
                body.len()
            ),
        ));
    }
    let mut data: Vec<f32> = body[..need]
        .chunks_exact(itemsize)
        .map(|c| {
            let mut b = [0u8; 8];
            b[..itemsize].copy_from_slice(c);
            if big_endian {
                b[..itemsize].reverse();
            }
            match itemsize {
                2 => half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
                4 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                _ => f64::from_le_bytes(b) as f32,
            }
        })
        .collect();
    if fortran && shape.len() > 1 {
        data = crate::pickle::fortran_to_c(&data, &shape);
    }
    Ok(NpyArray { shape, data })
}

/// Finds `'key': value` in a .npy header dict and returns the value text up to the next key.
fn header_field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_single = format!("'{key}':");
    let pat_double = format!("\"{key}\":");
    let at = header
        .find(&pat_single)
        .map(|i| i + pat_single.len())
        .or_else(|| header.find(&pat_double).map(|i| i + pat_double.len()))?;
    let rest = &header[at..];
    let rest_trim = rest.trim_start();
    if rest_trim.starts_with('(') {
        let end = rest_trim.find(')')?;
        return Some(&rest_trim[..=end]);
    }
    let end = rest_trim.find([',', '}']).unwrap_or(rest_trim.len());
    Some(&rest_trim[..end])
}

/// Reads a `.npy` file.
pub fn read_npy(path: &Path) -> Result<NpyArray, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_npy(&bytes, path)
}

/// Reads an optical flow `.npy` file, `[2,H,W]` or `[H,W,2]`, into a [`FlowField`].
/// `expected` (height, width) disambiguates and checks the size against the frame.
pub fn read_flow_npy(
    path: &Path,
    expected: Option<(usize, usize)>,
) -> Result<FlowField, DataError> {
    let arr = read_npy(path)?;
    flow_from_array(arr, path, expected)
}

/// Interprets a decoded array as flow; see [`read_flow_npy`].
pub fn flow_from_array(
    arr: NpyArray,
    path: &Path,
    expected: Option<(usize, usize)>,
) -> Result<FlowField, DataError> {
    let s = &arr.shape;
    if s.len() != 3 || (s[0] != 2 && s[2] != 2) {
        return Err(DataError::Shape {
            path: path.to_path_buf(),
            what: format!("flow array has shape {s:?}, expected [2,H,W] or [H,W,2]"),
        });
    }
    let chw_size = (s[1], s[2]);
    let hwc_size = (s[0], s[1]);
    let chw = match expected {
        Some(hw) if s[0] == 2 && chw_size == hw => true,
        Some(hw) if s[2] == 2 && hwc_size == hw => false,
        Some((h, w)) => {
            return Err(DataError::Shape {
                path: path.to_path_buf(),
                what: format!("flow array has shape {s:?}, the frame is {h}x{w} (expected [2,{h},{w}] or [{h},{w},2])"),
            })
        }
        // Without a frame size, [2,H,W] (the design's layout) wins when both could fit.
        None => s[0] == 2,
    };
    if chw {
        Ok(FlowField {
            height: s[1],
            width: s[2],
            data: arr.data,
        })
    } else {
        let (h, w) = (s[0], s[1]);
        let mut data = vec![0f32; 2 * h * w];
        for i in 0..h * w {
            data[i] = arr.data[2 * i];
            data[h * w + i] = arr.data[2 * i + 1];
        }
        Ok(FlowField {
            height: h,
            width: w,
            data,
        })
    }
}

/// Encodes a C-order array as `.npy` (format 1.0, little-endian).
pub fn encode_npy(shape: &[usize], data: &[f32], dtype: NpyDtype) -> Vec<u8> {
    let shape_text = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let descr = match dtype {
        NpyDtype::F16 => "<f2",
        NpyDtype::F32 => "<f4",
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Pad so the data starts on a 64-byte boundary, header ending in '\n'.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    match dtype {
        NpyDtype::F32 => data
            .iter()
            .for_each(|v| out.extend_from_slice(&v.to_le_bytes())),
        NpyDtype::F16 => data
            .iter()
            .for_each(|v| out.extend_from_slice(&half::f16::from_f32(*v).to_le_bytes())),
    }
    out
}

/// Writes a flow field as a `[2,H,W]` `.npy` file.
pub fn write_flow_npy(path: &Path, flow: &FlowField, dtype: NpyDtype) -> Result<(), DataError> {
    let bytes = encode_npy(&[2, flow.height, flow.width], &flow.data, dtype);
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_flow() -> FlowField {
        let (h, w) = (3, 4);
        FlowField {
            height: h,
            width: w,
            data: (0..2 * h * w).map(|i| i as f32 * 0.5 - 3.0).collect(),
        }
    }

    #[test]
    fn round_trip_f32_and_f16() {
        let flow = sample_flow();
        for dtype in [NpyDtype::F32, NpyDtype::F16] {
            let bytes = encode_npy(&[2, 3, 4], &flow.data, dtype);
            assert_eq!(
                (bytes.len() - 2 * 3 * 4 * if dtype == NpyDtype::F32 { 4 } else { 2 }) % 64,
                0
            );
            let arr = parse_npy(&bytes, Path::new("x.npy")).unwrap();
            let back = flow_from_array(arr, Path::new("x.npy"), Some((3, 4))).unwrap();
            assert_eq!(back, flow, "values are multiples of 0.5, exact in f16");
        }
    }

    #[test]
    fn hwc_big_endian_and_fortran() {
        // [H,W,2] big-endian f4, written by hand.
        let (h, w) = (4, 3);
        let mut hwc = Vec::new();
        for i in 0..h * w {
            hwc.push(i as f32);
            hwc.push(-(i as f32));
        }
        let header =
            format!("{{'descr': '>f4', 'fortran_order': False, 'shape': ({h}, {w}, 2), }}\n");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        hwc.iter()
            .for_each(|v| bytes.extend_from_slice(&v.to_be_bytes()));
        let flow = flow_from_array(
            parse_npy(&bytes, Path::new("b.npy")).unwrap(),
            Path::new("b.npy"),
            None,
        )
        .unwrap();
        assert_eq!((flow.height, flow.width), (4, 3));
        assert_eq!(flow.u(1, 2), 5.0);
        assert_eq!(flow.v(1, 2), -5.0);
        assert_eq!(flow.v(3, 1), -10.0);

        // The same [2,H,W] data in Fortran order.
        let c: Vec<f32> = (0..2 * h * w).map(|i| i as f32).collect();
        let mut f = vec![0f32; c.len()];
        for ch in 0..2 {
            for y in 0..h {
                for x in 0..w {
                    f[ch + 2 * (y + h * x)] = c[ch * h * w + y * w + x];
                }
            }
        }
        let header =
            format!("{{'descr': '<f4', 'fortran_order': True, 'shape': (2, {h}, {w}), }}\n");
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        f.iter()
            .for_each(|v| bytes.extend_from_slice(&v.to_le_bytes()));
        let arr = parse_npy(&bytes, Path::new("f.npy")).unwrap();
        assert_eq!(arr.data, c);
    }

    #[test]
    fn bad_files_are_named() {
        let err = parse_npy(b"not numpy at all", Path::new("/d/flow_003.npy")).unwrap_err();
        assert!(err.to_string().contains("flow_003.npy"), "{err}");
        let mut bytes = encode_npy(&[2, 3, 4], &sample_flow().data, NpyDtype::F32);
        bytes.truncate(bytes.len() - 5);
        let err = parse_npy(&bytes, Path::new("/d/flow_004.npy")).unwrap_err();
        assert!(
            err.to_string().contains("flow_004.npy") && err.to_string().contains("truncated"),
            "{err}"
        );
        let arr = NpyArray {
            shape: vec![3, 4, 5],
            data: vec![0.0; 60],
        };
        let err = flow_from_array(arr, Path::new("/d/flow_005.npy"), None).unwrap_err();
        assert!(
            err.to_string().contains("flow_005.npy") && err.to_string().contains("[3, 4, 5]"),
            "{err}"
        );
        let arr = NpyArray {
            shape: vec![2, 3, 4],
            data: vec![0.0; 24],
        };
        let err = flow_from_array(arr, Path::new("/d/flow_006.npy"), Some((4, 4))).unwrap_err();
        assert!(err.to_string().contains("flow_006.npy"), "{err}");
    }
}
