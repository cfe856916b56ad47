//! Middlebury `.flo` optical flow files: the tag float 202021.25 ("PIEH"), width and height
//! as little-endian i32, then interleaved (u, v) f32 per pixel in row-major order.

use std::path::Path;

use crate::{DataError, FlowField};

/// The `.flo` tag, "PIEH" read as a little-endian f32.
pub const FLO_TAG: f32 = 202021.25;

/// Parses `.flo` bytes; `path` only names the file in errors.
pub fn parse_flo(bytes: &[u8], path: &Path) -> Result<FlowField, DataError> {
    let bad = |what: String| DataError::Format {
        path: path.to_path_buf(),
        what,
    };
    if bytes.len() < 12 {
        return Err(bad(format!(
            "truncated .flo header ({} bytes)",
            bytes.len()
        )));
    }
    let tag = f32::from_le_bytes(bytes[0..4].try_into().unwrap());
    if tag != FLO_TAG {
        return Err(bad(format!(
            "not a Middlebury .flo file (tag {tag}, expected {FLO_TAG})"
        )));
    }
    let w = i32::from_le_bytes(bytes[4..8].try_into().unwrap());
    let h = i32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if !(1..=1 << 16).contains(&w) || !(1..=1 << 16).contains(&h) {
        return Err(bad(format!("implausible .flo size {w}x{h}")));
    }
    let (w, h) = (w as usize, h as usize);
    let body = &bytes[12..];
    if body.len() < w * h * 8 {
        return Err(bad(format!(
            "truncated: {w}x{h} flow needs {} data bytes, file has {}",
            w * h * 8,
            body.len()
        )));
    }
    let mut data = vec![0f32; 2 * w * h];
    for i in 0..w * h {
        data[i] = f32::from_le_bytes(body[8 * i..8 * i + 4].try_into().unwrap());
        data[w * h + i] = f32::from_le_bytes(body[8 * i + 4..8 * i + 8].try_into().unwrap());
    }
    Ok(FlowField {
        width: w,
        height: h,
        data,
    })
}

/// Reads a `.flo` file.
pub fn read_flo(path: &Path) -> Result<FlowField, DataError> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    parse_flo(&bytes, path)
}

/// Encodes a flow field as `.flo` bytes.
pub fn encode_flo(flow: &FlowField) -> Vec<u8> {
    let n = flow.width * flow.height;
    let mut out = Vec::with_capacity(12 + 8 * n);
    out.extend_from_slice(&FLO_TAG.to_le_bytes());
    out.extend_from_slice(&(flow.width as i32).to_le_bytes());
    out.extend_from_slice(&(flow.height as i32).to_le_bytes());
    for i in 0..n {
        out.extend_from_slice(&flow.data[i].to_le_bytes());
        out.extend_from_slice(&flow.data[n + i].to_le_bytes());
    }
    out
}

/// Writes a `.flo` file.
pub fn write_flo(path: &Path, flow: &FlowField) -> Result<(), DataError> {
    std::fs::write(path, encode_flo(flow)).map_err(|e| DataError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_layout() {
        let flow = FlowField {
            width: 3,
            height: 2,
            data: (0..12).map(|i| i as f32 * 0.25).collect(),
        };
        let bytes = encode_flo(&flow);
        assert_eq!(&bytes[0..4], b"PIEH");
        // First pixel's (u, v) are interleaved right after the header.
        assert_eq!(
            f32::from_le_bytes(bytes[16..20].try_into().unwrap()),
            flow.v(0, 0)
        );
        assert_eq!(parse_flo(&bytes, Path::new("f.flo")).unwrap(), flow);
        let err = parse_flo(&bytes[..30], Path::new("/x/flow_007.flo")).unwrap_err();
        assert!(
            err.to_string().contains("flow_007.flo") && err.to_string().contains("truncated"),
            "{err}"
        );
        let err = parse_flo(b"PIEX\x01\0\0\0\x01\0\0\0", Path::new("/x/flow_008.flo")).unwrap_err();
        assert!(err.to_string().contains("flow_008.flo"), "{err}");
    }
}
