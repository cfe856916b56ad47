//! The pickle reader against pickles written by Python's pickle + numpy (committed fixtures,
//! see tests/fixtures/pickle/make_fixtures.py) and against hand-written protocol 2 and 5 bytes.

use std::path::{Path, PathBuf};

use scenefilter_data::carla::{parse_meta, read_meta};
use scenefilter_data::pickle::{self, Value};
use scenefilter_data::DataError;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pickle")
        .join(name)
}

/// Element [i][j] of matrix k in every fixture.
fn expected(k: usize, i: usize, j: usize) -> f64 {
    (k * 100 + i * 4 + j) as f64 + 0.5
}

fn check_extrinsics(path: &Path) -> scenefilter_data::carla::CameraMeta {
    let meta = read_meta(path, 1024, 512).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(meta.extrinsics.len(), 3, "{}", path.display());
    for (k, m) in meta.extrinsics.iter().enumerate() {
        for i in 0..4 {
            for j in 0..4 {
                assert_eq!(
                    m[(i, j)],
                    expected(k, i, j),
                    "{} matrix {k} [{i}][{j}]",
                    path.display()
                );
            }
        }
    }
    meta
}

#[test]
fn numpy_list_of_float64_arrays_protocol_2() {
    let meta = check_extrinsics(&fixture("list_f64_p2.pkl"));
    let k = meta.intrinsics.expect("intrinsics key");
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (512.0, 512.0, 512.0, 256.0));
}

#[test]
fn numpy_stacked_float32_array_protocol_4() {
    let meta = check_extrinsics(&fixture("stacked_f32_p4.pkl"));
    assert!(meta.intrinsics.is_none());
    let v = pickle::from_bytes(&std::fs::read(fixture("stacked_f32_p4.pkl")).unwrap()).unwrap();
    let Some(Value::Array(a)) = v.get("extrinsics") else {
        panic!("not an array: {v:?}")
    };
    assert_eq!(a.shape, vec![3, 4, 4]);
    assert_eq!((a.dtype.kind, a.dtype.itemsize), ('f', 4));
    assert_eq!(v.get("town"), Some(&Value::Int(3)));
}

#[test]
fn numpy_list_of_float32_arrays_protocol_5_bytearray8() {
    let meta = check_extrinsics(&fixture("list_f32_p5.pkl"));
    assert_eq!(meta.intrinsics.unwrap().fx, 512.0);
}

#[test]
fn numpy_fortran_order_protocol_5() {
    check_extrinsics(&fixture("stacked_f64_fortran_p5.pkl"));
}

#[test]
fn numpy_big_endian_protocol_3() {
    check_extrinsics(&fixture("stacked_f64_bigendian_p3.pkl"));
}

#[test]
fn nested_lists_with_extra_keys_protocol_3() {
    let meta = check_extrinsics(&fixture("nested_lists_p3.pkl"));
    // 'fov': 90.0 gives intrinsics for the given frame size.
    let k = meta.intrinsics.unwrap();
    assert!((k.fx - 512.0).abs() < 1e-9);
    let v = pickle::from_bytes(&std::fs::read(fixture("nested_lists_p3.pkl")).unwrap()).unwrap();
    assert_eq!(
        v.get("extra"),
        Some(&Value::Tuple(vec![
            Value::Int(1),
            Value::None,
            Value::Bool(true),
            Value::Bytes(vec![0, 255])
        ]))
    );
}

#[test]
fn numpy_scalars_protocol_2() {
    let meta = check_extrinsics(&fixture("scalars_p2.pkl"));
    assert!((meta.intrinsics.unwrap().hfov_deg() - 70.0).abs() < 1e-9);
    let v = pickle::from_bytes(&std::fs::read(fixture("scalars_p2.pkl")).unwrap()).unwrap();
    assert_eq!(v.get("frames"), Some(&Value::Int(3)));
}

#[test]
fn the_python_fixture_meta_uses_nested_lists() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/carla/Town03/seq_0042/meta.pkl");
    let meta = read_meta(&path, 1024, 512).unwrap();
    assert_eq!(meta.extrinsics.len(), 3);
    assert_eq!(meta.extrinsics[1][(0, 3)], 12.0);
    assert_eq!(meta.extrinsics[2][(1, 3)], 6.2);
}

// ----- hand-written bytes ------------------------------------------------------------

/// Python 2-compatible pickles carry bytes as `_codecs.encode(latin1_text, 'latin1')`.
fn latin1_text(bytes: &[u8]) -> Vec<u8> {
    bytes
        .iter()
        .map(|&b| b as char)
        .collect::<String>()
        .into_bytes()
}

fn binunicode(s: &[u8]) -> Vec<u8> {
    let mut v = vec![b'X'];
    v.extend_from_slice(&(s.len() as u32).to_le_bytes());
    v.extend_from_slice(s);
    v
}

/// What numpy 1.x writes for `pickle.dumps({'extrinsics': [a, b]}, protocol=2)` with two
/// float64 arrays of shape (4, 4) (the second array's dtype is a memo reference), by hand.
fn protocol2_two_arrays(a: &[f64; 16], b: &[f64; 16]) -> Vec<u8> {
    let mut p = b"\x80\x02}q\x00".to_vec();
    p.extend(binunicode(b"extrinsics"));
    p.extend_from_slice(b"q\x01]q\x02(");
    for (n, m) in [a, b].iter().enumerate() {
        p.extend_from_slice(b"cnumpy.core.multiarray\n_reconstruct\nq\x03cnumpy\nndarray\nq\x04K\x00\x85q\x05c_codecs\nencode\nq\x06");
        p.extend(binunicode(b"b"));
        p.extend(binunicode(b"latin1"));
        p.extend_from_slice(b"\x86q\x07Rq\x08\x87q\x09Rq\x0a(K\x01K\x04K\x04\x86q\x0b");
        if n == 0 {
            p.extend_from_slice(b"cnumpy\ndtype\nq\x0c");
            p.extend(binunicode(b"f8"));
            p.extend_from_slice(b"\x89\x88\x87q\x0dRq\x0e(K\x03");
            p.extend(binunicode(b"<"));
            p.extend_from_slice(b"NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x0fb");
        } else {
            p.extend_from_slice(b"h\x0e"); // BINGET the dtype memoised (and BUILT) above
        }
        p.push(0x89); // not Fortran
        p.extend_from_slice(b"c_codecs\nencode\nq\x10");
        let raw: Vec<u8> = m.iter().flat_map(|v| v.to_le_bytes()).collect();
        p.extend(binunicode(&latin1_text(&raw)));
        p.extend(binunicode(b"latin1"));
        p.extend_from_slice(b"\x86q\x11Rq\x12tq\x13b");
    }
    p.extend_from_slice(b"es.");
    p
}

fn short_str(s: &str) -> Vec<u8> {
    let mut v = vec![0x8c, s.len() as u8];
    v.extend_from_slice(s.as_bytes());
    v
}

/// What numpy 2.x writes with protocol 5 for a stacked float32 [N,4,4] array: `_frombuffer`
/// with the data in-band (BYTEARRAY8 for a writable array, SHORT_BINBYTES when read-only).
fn protocol5_stacked(data: &[f32], n: usize, readonly: bool) -> Vec<u8> {
    let mut body = b"}\x94(".to_vec();
    body.extend(short_str("extrinsics"));
    body.push(0x94);
    body.extend(short_str("numpy._core.numeric"));
    body.extend(short_str("_frombuffer"));
    body.extend_from_slice(b"\x93\x94(");
    let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    if readonly {
        assert!(raw.len() < 256);
        body.extend_from_slice(&[b'C', raw.len() as u8]);
    } else {
        body.push(0x96);
        body.extend_from_slice(&(raw.len() as u64).to_le_bytes());
    }
    body.extend_from_slice(&raw);
    body.push(0x94);
    body.extend(short_str("numpy"));
    body.extend(short_str("dtype"));
    body.extend_from_slice(b"\x93\x94");
    body.extend(short_str("f4"));
    body.extend_from_slice(b"\x89\x88\x87\x94R\x94(K\x03");
    body.extend(short_str("<"));
    body.extend_from_slice(b"NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b");
    body.extend_from_slice(&[b'K', n as u8, b'K', 4, b'K', 4, 0x87, 0x94]);
    body.extend(short_str("C"));
    body.extend_from_slice(b"\x94t\x94R\x94");
    body.extend(short_str("weather"));
    body.extend(short_str("WetSunset"));
    body.extend_from_slice(b"u.");
    let mut p = vec![0x80, 5, 0x95];
    p.extend_from_slice(&(body.len() as u64).to_le_bytes());
    p.extend(body);
    p
}

#[test]
fn hand_written_protocol_2_numpy_arrays() {
    let a: [f64; 16] = std::array::from_fn(|i| i as f64 * 1.25 - 3.0);
    let b: [f64; 16] = std::array::from_fn(|i| 1e6 + i as f64 / 3.0);
    let bytes = protocol2_two_arrays(&a, &b);
    let meta = parse_meta(&bytes, Path::new("meta.pkl"), 64, 32).unwrap();
    assert_eq!(meta.extrinsics.len(), 2);
    for i in 0..16 {
        assert_eq!(meta.extrinsics[0][(i / 4, i % 4)], a[i]);
        assert_eq!(meta.extrinsics[1][(i / 4, i % 4)], b[i]);
    }
}

#[test]
fn hand_written_protocol_5_stacked_float32() {
    let data: Vec<f32> = (0..32).map(|i| i as f32 * 0.5).collect();
    for readonly in [false, true] {
        let bytes = protocol5_stacked(&data, 2, readonly);
        let meta = parse_meta(&bytes, Path::new("meta.pkl"), 64, 32).unwrap();
        assert_eq!(meta.extrinsics.len(), 2);
        assert_eq!(meta.extrinsics[1][(3, 3)], 15.5);
        assert_eq!(meta.extrinsics[0][(1, 2)], 3.0);
        let v = pickle::from_bytes(&bytes).unwrap();
        assert_eq!(v.get("weather"), Some(&Value::Str("WetSunset".into())));
    }
}

#[test]
fn broken_pickles_are_errors_naming_the_file() {
    let good = protocol5_stacked(&[0.0; 32], 2, false);
    let path = Path::new("/data/Town01/seq_0001/meta.pkl");
    for (what, bytes) in [
        ("truncated", good[..good.len() / 2].to_vec()),
        ("garbage", b"this is not a pickle".to_vec()),
        ("empty", Vec::new()),
        ("protocol 9", b"\x80\x09N.".to_vec()),
    ] {
        let err = parse_meta(&bytes, path, 64, 32).unwrap_err();
        assert!(matches!(err, DataError::Pickle { .. }), "{what}: {err:?}");
        assert!(
            err.to_string().contains("seq_0001/meta.pkl"),
            "{what}: {err}"
        );
    }
    // Out-of-band buffers cannot be resolved from the file alone.
    let err = pickle::from_bytes(b"\x80\x05\x97.").unwrap_err();
    assert!(err.to_string().contains("out-of-band"), "{err}");
    // A numpy array whose data does not match its shape.
    let mut bad = protocol5_stacked(&[0.0; 32], 2, true);
    let at = bad.iter().position(|&b| b == b'C').unwrap();
    bad[at + 1] -= 4;
    bad.remove(at + 2);
    bad.remove(at + 2);
    bad.remove(at + 2);
    bad.remove(at + 2);
    let frame_len = (bad.len() - 11) as u64;
    bad[3..11].copy_from_slice(&frame_len.to_le_bytes());
    let err = parse_meta(&bad, path, 64, 32).unwrap_err();
    assert!(err.to_string().contains("needs 128 bytes"), "{err}");
}

#[test]
fn wrong_extrinsics_shapes_are_errors() {
    let path = Path::new("/d/meta.pkl");
    let three_by_three = Value::Dict(vec![(
        Value::Str("extrinsics".into()),
        Value::List(vec![Value::List(vec![
            Value::List(vec![
                Value::Float(1.0);
                3
            ]);
            3
        ])]),
    )]);
    let err = parse_meta(&pickle::to_bytes(&three_by_three), path, 8, 8).unwrap_err();
    assert!(
        matches!(err, DataError::Shape { .. }) && err.to_string().contains("[1, 3, 3]"),
        "{err}"
    );
    let ragged = Value::Dict(vec![(
        Value::Str("extrinsics".into()),
        Value::List(vec![
            Value::List(vec![Value::Float(1.0)]),
            Value::List(vec![]),
        ]),
    )]);
    let err = parse_meta(&pickle::to_bytes(&ragged), path, 8, 8).unwrap_err();
    assert!(matches!(err, DataError::Shape { .. }), "{err}");
    let missing = Value::Dict(vec![(Value::Str("poses".into()), Value::None)]);
    let err = parse_meta(&pickle::to_bytes(&missing), path, 8, 8).unwrap_err();
    assert!(err.to_string().contains("'extrinsics'"), "{err}");
    let not_dict = Value::List(vec![]);
    let err = parse_meta(&pickle::to_bytes(&not_dict), path, 8, 8).unwrap_err();
    assert!(err.to_string().contains("dict"), "{err}");
}
