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
