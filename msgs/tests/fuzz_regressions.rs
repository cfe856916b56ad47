//! Inputs found by (or written while) fuzzing the decoders of outside data (`fuzz/`,
//! targets `cdr`, `image`, `bag`) that once crashed, hung or allocated without bound; each
//! must now be refused with an error naming the problem, quickly and without a panic.

use std::sync::mpsc;
use std::time::Duration;

use scenefilter_msgs::bag::{Bag, BagError};

/// Runs `f` on a thread and fails the test (instead of hanging it) after a generous limit.
fn within<T: Send + 'static>(secs: u64, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(secs))
        .unwrap_or_else(|_| panic!("did not finish within {secs} s (hang)"))
}

/// Opens and reads all of `tests/fuzz_inputs/NAME` (within 120 s), which must fail: returns
/// the error's text, checked to name the file.
fn error_reading_fuzz_input(name: &'static str, why_it_fails: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz_inputs")
        .join(name);
    let outcome = within(120, move || match Bag::open(&path) {
        Err(e) => Err(e),
        Ok(bag) => bag.read_all().map(|m| m.len()),
    });
    let text = outcome.expect_err(why_it_fails).to_string();
    assert!(text.contains(name), "{text}");
    text
}

/// A `.db3` whose `messages` is a recursive view, not a table: every query on it ran
/// forever (opening the bag counted its messages without end).
#[test]
fn sqlite_bag_with_a_view_for_a_table_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("view.db3");
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute_batch(
        "CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
           serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
         INSERT INTO topics VALUES (1, '/clock', 'rosgraph_msgs/msg/Clock', 'cdr', '');
         CREATE VIEW messages AS WITH RECURSIVE c(n) AS (SELECT 1 UNION ALL SELECT n + 1 FROM c) \
           SELECT n AS id, 1 AS topic_id, n AS timestamp, x'00010000' AS data FROM c;",
    )
    .unwrap();
    drop(conn);
    let err = within(120, move || Bag::open(&path).map(|_| ())).unwrap_err();
    assert!(matches!(err, BagError::Sqlite { .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("`messages` is a view, not a table"), "{text}");
    assert!(text.contains("view.db3"), "{text}");
}

/// Writes a minimal rosbag2 sqlite3 file (one `/clock` message) whose `topics` table has
/// an extra column, named `extra` in the SQL, and returns its bytes.
fn db3_with_extra_topics_column(dir: &std::path::Path) -> Vec<u8> {
    let path = dir.join("plain.db3");
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute_batch(
        "CREATE TABLE topics (id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
           serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL, \
           zzzzextra TEXT);
         INSERT INTO topics VALUES (1, '/clock', 'rosgraph_msgs/msg/Clock', 'cdr', '', '');
         CREATE TABLE messages (id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
           timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         INSERT INTO messages VALUES (1, 1, 5, x'000100000c000000ffc99a3b');",
    )
    .unwrap();
    drop(conn);
    std::fs::read(&path).unwrap()
}

/// The fuzzer's find (target `bag`, after 12 runs): a `.db3` whose `topics` table has a
/// column name that is not UTF-8 made rusqlite's `column_names()` panic while opening.
#[test]
fn sqlite_bag_with_a_non_utf8_column_name_does_not_panic() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = db3_with_extra_topics_column(dir.path());
    // The schema text is stored verbatim: replace the column's name with invalid UTF-8.
    let at = bytes
        .windows(9)
        .position(|w| w == b"zzzzextra")
        .expect("column name in the file");
    bytes[at..at + 9].copy_from_slice(b"\xa2\x99\x9a\x8d\x9a\x9b\xa0\x8e\xff");
    let path = dir.path().join("bad_column.db3");
    std::fs::write(&path, &bytes).unwrap();
    // The extra column is not one the reader needs: the bag opens and reads as before.
    let bag = Bag::open(&path).expect("opens");
    let messages = bag.read_all().expect("reads");
    assert_eq!(messages.len(), 1);
    assert_eq!(messages[0].log_time_ns, 5);
    assert_eq!(bag.topics()[0].name, "/clock");
}

/// The fuzzer's find (target `bag`): an unfinished MCAP file (a rosbags-written bag cut in
/// half) whose schema record's string length prefix says 2.8 GiB. The `mcap` crate reserves
/// that much (address space only: it is never written) before finding the record too short,
/// which trips libFuzzer's 1 GiB allocation limit. The prefix is a u32, so this is bounded
/// at 4 GiB; what must hold is that reading fails cleanly, naming the file.
#[test]
fn mcap_with_a_huge_string_length_prefix_is_a_clean_error() {
    error_reading_fuzz_input(
        "mcap_schema_string_of_2_8_gib.mcap",
        "the schema record is corrupt",
    );
}

/// The fuzzer's find (target `bag`): an uncompressed chunk holding a record whose length
/// is near `u64::MAX`. `mcap` 0.26 adds the 9-byte record header to it unchecked: an
/// overflow panic with overflow checks, an out-of-range slice panic without. The reader
/// now checks the chunk's record framing first and reports the chunk.
#[test]
fn mcap_chunk_record_with_an_overflowing_length_is_a_clean_error() {
    let text = error_reading_fuzz_input(
        "mcap_chunk_record_length_overflow.mcap",
        "the chunk is corrupt",
    );
    assert!(text.contains("claims"), "{text}");
}

/// The fuzzer's find (target `bag`, a 10 s timeout): an unfinished MCAP file whose record
/// claims a length under 4 GiB but far beyond the file. The reader's record limit was
/// 4 GiB, so `mcap` zero-filled a buffer that large before finding the file short. The limit
/// is now the file's length: the record is reported at once as running past the end.
#[test]
fn mcap_record_longer_than_the_file_is_reported_without_allocating_it() {
    let text = error_reading_fuzz_input("mcap_record_longer_than_the_file.mcap", "the file is cut");
    assert!(text.contains("past the end of the file"), "{text}");
}
