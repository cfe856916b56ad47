//! Inputs found by (or written while) fuzzing the dataset decoders (`fuzz/`, target
//! `carla`) that once crashed, hung or allocated without bound; each must now be refused
//! with an error naming the problem, quickly.

use std::path::Path;
use std::time::Instant;

use scenefilter_model::data::pickle::{self, PickleError};
use scenefilter_model::data::{carla, DataError};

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
