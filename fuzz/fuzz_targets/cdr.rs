//! CDR of every message type in scenefilter-msgs. The first byte picks the type (index
//! into `TYPES`, modulo its length); the rest is the CDR sample with its 4-byte header.
//!
//! Checks: no panic; a sample that decodes re-encodes, and the re-encoding decodes to the
//! same bytes again (encode . decode is idempotent); `decode_value` by name agrees.
#![no_main]

use libfuzzer_sys::fuzz_target;
use scenefilter_msgs::bag::decode::decode_value;
use scenefilter_msgs::{from_cdr, to_cdr, RosMessage};

fn check<T: RosMessage>(bytes: &[u8]) {
    let by_name = decode_value(&T::type_name(), bytes);
    let Ok(msg) = from_cdr::<T>(bytes) else {
        assert!(
            by_name.is_err(),
            "{}: decode_value accepted what from_cdr refused",
            T::type_name()
        );
        return;
    };
    assert!(
        matches!(by_name, Ok(Some(_))),
        "{}: decode_value refused what from_cdr accepted",
        T::type_name()
    );
    let once = to_cdr(&msg).expect("a decoded message re-encodes");
    let again: T = from_cdr(&once).expect("a re-encoded message decodes");
    let twice = to_cdr(&again).expect("re-encodes");
    assert_eq!(
        once,
        twice,
        "{}: encode/decode is not idempotent",
        T::type_name()
    );
}

macro_rules! types {
    ([$($ty:ty),* $(,)?]) => {
        const TYPES: &[fn(&[u8])] = &[$(check::<$ty>),*];
    };
}

// In the order of `scenefilter_msgs::bag::decode::known_types()` (the seeds rely on it).
scenefilter_msgs::for_each_message_type!(types);

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    TYPES[sel as usize % TYPES.len()](rest);
});
