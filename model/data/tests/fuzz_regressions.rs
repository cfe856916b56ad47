//! Inputs found by (or written while) fuzzing the dataset decoders (`fuzz/`, target
//! `carla`) that once crashed, hung or allocated without bound; each must now be refused
//! with an error naming the problem, quickly.

use std::path::Path;
use std::time::Instant;

use scenefilter_data::pickle::{self, PickleError};
use scenefilter_data::{carla, DataError};

/// `x = []` then forty times `x = [x, x]`, pickled by Python (protocol 2): 286 bytes whose
/// memo references stand for 2^40 lists once copied out. It hung, growing without bound.
const PICKLE_SHARED_2_POW_40: &str = "80025d7100285d7101285d7102285d7103285d7104285d7105285d7106285d7107285d7108285d7109285d710a285d710b285d710c285d710d285d710e285d710f285d7110285d7111285d7112285d7113285d7114285d7115285d7116285d7117285d7118285d7119285d711a285d711b285d711c285d711d285d711e285d711f285d7120285d7121285d7122285d7123285d7124285d7125285d7126285d7127285d7128682865682765682665682565682465682365682265682165682065681f65681e65681d65681c65681b65681a65681965681865681765681665681565681465681365681265681165681065680f65680e65680d65680c65680b65680a656809656808656807656806656805656804656803656802656801652e";

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

#[test]
fn pickle_with_exponentially_shared_lists_is_refused() {
    let bytes = unhex(PICKLE_SHARED_2_POW_40);
    let started = Instant::now();
    let err = pickle::from_bytes(&bytes).unwrap_err();
    assert_eq!(err, PickleError::TooLarge);
    assert!(err.to_string().contains("too many values"), "{err}");
    // Generous: it used to run for hours; refusing takes milliseconds.
    assert!(started.elapsed().as_secs() < 30);
    // Through meta.pkl the error names the file.
    let err = carla::parse_meta(&bytes, Path::new("seq/meta.pkl"), 1024, 512).unwrap_err();
    assert!(matches!(err, DataError::Pickle { .. }), "{err}");
    assert!(err.to_string().starts_with("seq/meta.pkl: "), "{err}");
}

/// The fuzzer's find (target `carla`, a panic after 55,902 runs): BUILD on a dict whose
/// state is that same dict (a memo reference). The decoder borrowed the dict's RefCell
/// mutably and immutably at once: "already mutably borrowed". Written here by hand:
/// `{'a': 1}` (EMPTY_DICT, BINPUT 0, MARK, 'a', 1, SETITEMS), BINGET 0, BUILD, STOP.
const PICKLE_DICT_BUILT_WITH_ITSELF: &[u8] = b"\x80\x02}q\x00(X\x01\x00\x00\x00aK\x01uh\x00b.";

#[test]
fn dict_built_with_itself_decodes_unchanged() {
    let value = pickle::from_bytes(PICKLE_DICT_BUILT_WITH_ITSELF).unwrap();
    let pickle::Value::Dict(entries) = value else {
        panic!("expected a dict, found a {}", value.kind());
    };
    assert_eq!(
        entries,
        vec![(pickle::Value::Str("a".into()), pickle::Value::Int(1))],
        "updating a dict with itself must not duplicate its entries"
    );
    // And the fuzzer's input itself (its first byte picks the pickle decoder).
    let found = unhex(FUZZ_DICT_BUILT_WITH_ITSELF);
    let _ = pickle::from_bytes(&found[1..]);
}

/// `fuzz/artifacts/carla/crash-355d83f9...`: the same BUILD among other opcodes.
const FUZZ_DICT_BUILT_WITH_ITSELF: &str = "0080027d710028323232323232323232323232323232323232323232323232323232323232323232323232323232323232323232323232323232323232323232323262797465730a7104580100000062710558ffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff62756185710e52710f752e";

/// The same built ten times (`x = [x, x]`), pickled by Python: 1024 leaves once copied.
const PICKLE_SHARED_2_POW_10: &str = "80025d7100285d7101285d7102285d7103285d7104285d7105285d7106285d7107285d7108285d7109285d710a680a656809656808656807656806656805656804656803656802656801652e";

#[test]
fn moderately_shared_pickle_still_decodes() {
    fn leaves(v: &pickle::Value) -> usize {
        match v {
            pickle::Value::List(items) if items.is_empty() => 1,
            pickle::Value::List(items) => items.iter().map(leaves).sum(),
            other => panic!("expected a list, found a {}", other.kind()),
        }
    }
    let value = pickle::from_bytes(&unhex(PICKLE_SHARED_2_POW_10)).unwrap();
    assert_eq!(leaves(&value), 1024);
}

/// The fuzzer's find (target `carla`, a timeout): a meta.pkl (numpy 2 pickle, float32
/// extrinsics [2,4,4]) whose first matrix has 8.8e12 in its rotation part. The values are
/// finite, so parse_meta accepts them, but nalgebra's `UnitQuaternion::from_matrix` iterates
/// until convergence: `odom_poses` hung, in the fit's perturbation loop, which never ends
/// once the residual (~1e25) no longer changes in f64. Fixed: a matrix far from a rotation
/// is orthonormalised by Gram-Schmidt instead. The reader must still accept non-rigid
/// matrices: the shared pickle fixtures hold some.
const META_PKL_HUGE_ROTATION_ENTRY: &str = "800495ac010000000000007d94288c0a65787472696e73696373948c166e756d70792e5f636f72652e6d756c74696172726179948c0c5f7265636f6e7374727563749493948c056e756d7079948c076e6461727261799493944b0085944301629487945294284b014b024b044b04879468058c0564747970659493948c02663494898887945294284b038c013c944e4e4e4affffffff4affffffff4b007494628943800000803f000000000000000000000000000000000000803f000000000000000000000055000000000000803f000000000000000000000000000000000000803f0000803f000000000000000000000000000000000000803f000000000000000000000000000000000000803f000000000000000000000000000000000000803f947494628c014b94680468074b008594680987945294284b014b034b038694680e8c02663894898887945294284b0368124e4e4e4affffffff4affffffff4b00749462894348000000000000f03f000000000000000000000000000000000000000000000000000000000000f03f000000000000000000000000000000000000000000000000000002000000f03f94749462752e";

#[test]
fn odom_poses_of_extrinsics_with_a_huge_rotation_entry_return() {
    let bytes = unhex(META_PKL_HUGE_ROTATION_ENTRY);
    let meta = carla::parse_meta(&bytes, Path::new("meta.pkl"), 1024, 512).unwrap();
    assert_eq!(meta.extrinsics.len(), 2);
    assert!(meta.extrinsics[0].iter().any(|v| v.abs() > 1e12));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let poses = carla::odom_poses(&meta.extrinsics, carla::ExtrinsicsConvention::CameraToWorld);
        let _ = tx.send(poses.len());
    });
    let n = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("odom_poses did not return within 120 s (hang)");
    assert_eq!(n, 2);
}
