//! The read-only bag commands of `bag_replay`: `--info` (what `ros2 bag info` prints) and
//! `--echo TOPIC` (a topic's messages decoded, like `ros2 topic echo`). Neither needs DDS.

use std::io::Write;

use anyhow::{bail, Context as _};
use scenefilter_msgs::bag::{decode, Bag, ReadOptions};

/// Arrays longer than this are shortened in `--echo` output unless `--full`.
pub const ECHO_ARRAY_LIMIT: usize = 16;

/// `ros2 bag info`'s report of a bag.
pub fn info_text(bag: &Bag) -> String {
    let mut out = String::new();
    let files: Vec<String> = bag
        .files()
        .iter()
        .map(|f| {
            f.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    let size: u64 = bag
        .files()
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum();
    let pad = |label: &str| format!("{label:<19}");
    out += &format!("{}{}\n", pad("Files:"), files.join("\n                   "));
    out += &format!("{}{}\n", pad("Bag size:"), human_size(size));
    out += &format!("{}{}\n", pad("Storage id:"), bag.storage().identifier());
    if let Some(meta) = bag.metadata() {
        if !meta.ros_distro.is_empty() {
            out += &format!("{}{}\n", pad("ROS Distro:"), meta.ros_distro);
        }
    }
    out += &format!("{}{}\n", pad("Duration:"), seconds(bag.duration_ns()));
    out += &format!("{}{}\n", pad("Start:"), date_time(bag.start_ns()));
    out += &format!("{}{}\n", pad("End:"), date_time(bag.end_ns()));
    out += &format!("{}{}\n", pad("Messages:"), bag.message_count());
    let mut first = true;
    for t in bag.topics() {
        let label = if first {
            pad("Topic information:")
        } else {
            pad("")
        };
        first = false;
        out += &format!(
            "{label}Topic: {} | Type: {} | Count: {} | Serialization Format: {}\n",
            t.name, t.type_name, t.message_count, t.serialization_format
        );
    }
    if bag.topics().is_empty() {
        out += &format!("{}\n", pad("Topic information:"));
    }
    for w in bag.warnings() {
        out += &format!("{}{w}\n", pad("Warning:"));
    }
    out
}

/// Prints `topic`'s messages decoded: YAML documents separated by `---` (as `ros2 topic
/// echo`), or one JSON object per line. Returns how many were printed.
pub fn echo(
    bag: &Bag,
    topic: &str,
    json: bool,
    full: bool,
    out: &mut impl Write,
) -> anyhow::Result<u64> {
    let Some(info) = bag.topic(topic) else {
        let names: Vec<&str> = bag.topics().iter().map(|t| t.name.as_str()).collect();
        bail!(
            "{}: no topic {topic} (the bag has: {})",
            bag.path().display(),
            names.join(", ")
        );
    };
    if !decode::is_known(&info.type_name) {
        bail!(
            "{topic}: type {} is not one scenefilter decodes (known: {})",
            info.type_name,
            decode::known_types().join(", ")
        );
    }
    let options = ReadOptions {
        topics: Some(vec![topic.to_owned()]),
        ..Default::default()
    };
    let mut count = 0;
    for item in bag.messages(&options)? {
        let m = item?;
        let mut value = decode::decode_value(&m.topic.type_name, &m.data)
            .with_context(|| format!("{topic}: message at log time {} ns", m.log_time_ns))?
            .context("type without a decoder")?;
        if !full {
            decode::shorten_arrays(&mut value, ECHO_ARRAY_LIMIT);
        }
        if json {
            let line =
                serde_json::json!({"topic": topic, "log_time_ns": m.log_time_ns, "message": value});
            writeln!(out, "{line}")?;
        } else {
            let yaml = serde_yaml::to_string(&value)?;
            writeln!(out, "{yaml}---")?;
        }
        count += 1;
    }
    Ok(count)
}

fn human_size(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < units.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", units[unit])
    }
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09}s", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// `Nov 14 2023 22:13:20.000000000 (1700000000.000000000)` (UTC).
fn date_time(ns: u64) -> String {
    let secs = (ns / 1_000_000_000) as i64;
    let nanos = ns % 1_000_000_000;
    let (y, m, d) = civil_from_days(secs.div_euclid(86_400));
    let rem = secs.rem_euclid(86_400);
    let months = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    format!(
        "{} {:>2} {y} {:02}:{:02}:{:02}.{nanos:09} ({secs}.{nanos:09})",
        months[(m - 1) as usize],
        d,
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Days since 1970-01-01 to (year, month, day), after Howard Hinnant's `civil_from_days`.
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_and_sizes() {
        assert_eq!(
            date_time(1_700_000_000_000_000_000),
            "Nov 14 2023 22:13:20.000000000 (1700000000.000000000)"
        );
        assert_eq!(date_time(0), "Jan  1 1970 00:00:00.000000000 (0.000000000)");
        assert_eq!(
            date_time(951_782_400_500_000_000),
            "Feb 29 2000 00:00:00.500000000 (951782400.500000000)"
        );
        assert_eq!(seconds(400_000_000), "0.400000000s");
        assert_eq!(human_size(465_843), "454.9 KiB");
    }
}
