//! Load over loopback DDS (private network namespace): a flood of camera + flow at 3x the
//! rate `perception_node` sustains (15 s in CI; 60 s with `--ignored`), and a soak of
//! 20,000 frames at a reduced resolution (`--ignored`). They print what they measured
//! (rates, drops, memory, threads, fds, latency percentiles) for README.md.
//!
//! ```text
//! cargo test --workspace --locked --features scenefilter-node/rerun --test load -- --ignored --nocapture
//! ```

use std::time::{Duration, Instant};

use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_tests::graph::{diag, percentile, sleep_ms, Probe};
use scenefilter_tests::in_private_netns;
use scenefilter_tests::procs::{
    node_command, node_command_at, proc_stats, wait_until, Proc, ProcStats,
};

const LONG: Duration = Duration::from_secs(60);

/// Frames dropped, by every cause the node counts.
fn dropped_total(d: &DiagnosticArray) -> u64 {
    d.status[0]
        .values
        .iter()
        .filter(|kv| kv.key.starts_with("dropped."))
        .filter_map(|kv| kv.value.parse::<u64>().ok())
        .sum()
}

fn rejected_total(d: &DiagnosticArray) -> u64 {
    d.status[0]
        .values
        .iter()
        .filter(|kv| kv.key.starts_with("rejected."))
        .filter_map(|kv| kv.value.parse::<u64>().ok())
        .sum()
}

fn median(v: &mut [u64]) -> u64 {
    v.sort_unstable();
    v[v.len() / 2]
}

/// The flood: calibrates the node's sustained rate, then floods at 3x that for `secs`.
fn flood(test: &str, domain: u16, secs: u64) {
    if !in_private_netns(test) {
        return;
    }
    // The `seed`-configuration network at 64x128 on one compute thread: a node that is slow enough
    // (tens of frames a second) for a 3x flood to be cheap to publish on 2 cores.
    let (w, h) = (128, 64);
    let cmd = node_command_at(
        domain,
        (w, h),
        &["flow_timeout:=0.3", "threads:=1", "random_config:=seed"],
    );
    let mut node = Proc::spawn("perception_node", cmd);
    let probe = Probe::start(domain, "flooder", false);
    probe.wait_for_node(LONG);
    sleep_ms(1000);
    let mut ms = 0i64;
    probe.send_until_output(ms, w, h, LONG);
    ms += 10_000;

    // Calibration: as fast as the node takes them, one at a time (3 s).
    let started = Instant::now();
    let mut done = 0u32;
    while started.elapsed() < Duration::from_secs(3) {
        let n = probe.odom_count();
        probe.send(ms, w, h);
        ms += 100;
        let t = Instant::now();
        while probe.odom_count() == n && t.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_micros(200));
        }
        done += 1;
    }
    let sustained = done as f64 / started.elapsed().as_secs_f64();
    let flood_hz = 3.0 * sustained;
    sleep_ms(1500);
    let d0 = probe.wait_diag(LONG, "a report after calibration", |_| true);
    let (in0, out0, drop0) = (
        diag(&d0, "frames_in"),
        probe.odom_count(),
        dropped_total(&d0),
    );
    let pid = node.pid();
    let before = proc_stats(pid).unwrap();

    // The flood.
    let period = Duration::from_secs_f64(1.0 / flood_hz);
    let flood_start = Instant::now();
    let mut samples: Vec<(f64, ProcStats)> = Vec::new();
    let mut next_sample = flood_start;
    let mut next = flood_start;
    let mut sent = 0u64;
    while flood_start.elapsed() < Duration::from_secs(secs) {
        probe.send(ms, w, h);
        ms += 100;
        sent += 1;
        if Instant::now() >= next_sample {
            samples.push((
                flood_start.elapsed().as_secs_f64(),
                proc_stats(pid).expect("the node runs"),
            ));
            next_sample += Duration::from_millis(250);
        }
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let flood_s = flood_start.elapsed().as_secs_f64();
    let out_flood = probe.odom_count() - out0;
    // Settle: the last frames leave the synchroniser and the node reports them.
    sleep_ms(2000);
    let received_total = probe.odom_count() as u64;
    let d = probe.wait_diag(LONG, "frames_out equal to the outputs received", |d| {
        diag(d, "frames_out") == received_total
    });
    assert!(node.is_running(), "the node survives the flood");
    let frames_in = diag(&d, "frames_in") - in0;
    let dropped = dropped_total(&d) - drop0;
    let out_total = probe.odom_count() - out0;
    let in_rate = frames_in as f64 / flood_s;
    let out_rate = out_flood as f64 / flood_s;

    // Memory: warm-up is the first fifth of the flood; steady state the median after it.
    let warm = samples
        .iter()
        .position(|(t, _)| *t >= flood_s / 5.0)
        .unwrap();
    let later = &samples[warm..];
    let rss: Vec<u64> = later.iter().map(|(_, s)| s.rss_kb).collect();
    let peak = *rss.iter().max().unwrap();
    let steady = median(&mut rss.clone());
    let q = later.len() / 4;
    let first_q = median(&mut rss[..q.max(1)].to_vec());
    let last_q = median(&mut rss[later.len() - q.max(1)..].to_vec());
    let after = proc_stats(pid).unwrap();
    println!(
        "flood {secs} s: node sustains {sustained:.1} frames/s one at a time; published \
         {sent} camera+flow pairs at {:.1}/s (target {flood_hz:.1}/s, {:.2}x), the node \
         received {frames_in} ({in_rate:.1}/s) and output {out_total} ({out_rate:.1}/s during \
         the flood); dropped {dropped} (newest_wins {}, camera_queue_full {}), rejected {}; \
         RSS steady {steady} KiB, peak {peak} KiB ({:+.1} %), first/last quarter median \
         {first_q}/{last_q} KiB, VmHWM {} KiB (start-up included); threads {} -> {}, fds {} -> {}",
        sent as f64 / flood_s,
        sent as f64 / flood_s / sustained,
        diag(&d, "dropped.newest_wins"),
        diag(&d, "dropped.camera_queue_full"),
        rejected_total(&d),
        100.0 * (peak as f64 / steady as f64 - 1.0),
        after.hwm_kb,
        before.threads,
        after.threads,
        before.fds,
        after.fds,
    );
    // It keeps publishing at its own pace: at least half the calibrated rate.
    assert!(
        out_rate >= 0.5 * sustained,
        "output {out_rate:.1}/s under a flood, {sustained:.1}/s unloaded"
    );
    assert!(
        frames_in as f64 >= 2.0 * out_total as f64,
        "the flood was a flood"
    );
    // Everything that arrived is output, dropped (counted) or rejected (counted).
    assert_eq!(
        frames_in,
        out_total as u64 + dropped + rejected_total(&d) - rejected_total(&d0),
        "frames in = out + dropped + rejected"
    );
    assert!(dropped > 0);
    assert!(
        peak as f64 <= 1.10 * steady as f64,
        "peak RSS {peak} KiB more than 10 % over the steady {steady} KiB"
    );
    assert!(
        last_q as f64 <= 1.10 * first_q as f64,
        "RSS grows: {first_q} -> {last_q} KiB"
    );
    assert_eq!(after.threads, before.threads, "no threads leak");
    node.signal("TERM");
    let status = node.wait_timeout(Duration::from_secs(30)).expect("exit");
    assert!(status.success(), "{status}");
}

#[test]
fn flood_at_3x_for_15_s() {
    flood("flood_at_3x_for_15_s", 121, 15);
}

#[test]
#[ignore = "60 s; run with --ignored (README, Reliability)"]
fn flood_at_3x_for_60_s() {
    flood("flood_at_3x_for_60_s", 122, 60);
}

#[test]
#[ignore = "several minutes; run with --ignored (README, Reliability)"]
fn soak_20000_frames() {
    if !in_private_netns("soak_20000_frames") {
        return;
    }
    // SOAK_FRAMES=N runs a longer soak (the README quotes one of 100,000).
    let frames: usize = std::env::var("SOAK_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    const DOMAIN: u16 = 123;
    // Reduced resolution: 64x32 frames into the tiny network.
    let (w, h) = (64, 32);
    let mut node = Proc::spawn(
        "perception_node",
        node_command(DOMAIN, &["flow_timeout:=0.3", "threads:=1"]),
    );
    let probe = Probe::start(DOMAIN, "soak", true);
    probe.wait_for_node(LONG);
    sleep_ms(1000);
    probe.send_until_output(0, w, h, LONG);
    let base = probe.odom_count();
    let pid = node.pid();
    let started = Instant::now();
    let mut stats: Vec<(usize, ProcStats)> = vec![(0, proc_stats(pid).unwrap())];
    let mut lost = 0usize;
    // One frame at a time: the next goes out when the previous one's output came (or 2 s).
    // Stamps advance 100 ms a frame (a 10 Hz camera, replayed as fast as the node runs).
    for i in 1..=frames {
        let ms = 1000 + i as i64 * 100;
        probe.send(ms, w, h);
        let t = Instant::now();
        while probe.odom_count() < base + i - lost {
            if t.elapsed() > Duration::from_secs(2) {
                lost += 1;
                break;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        if i % 1000 == 0 {
            let s = proc_stats(pid).expect("the node runs");
            stats.push((i, s));
        }
    }
    let wall = started.elapsed().as_secs_f64();
    sleep_ms(1500);
    let lat: Vec<f64> = probe.rx().latencies_s.clone();
    let d = probe.wait_diag(LONG, "a final report", |_| true);
    assert!(
        lat.len() >= frames - 10,
        "{} latencies for {frames} frames",
        lat.len()
    );
    let first = &lat[1..1001];
    let last = &lat[lat.len() - 1000..];
    let pct = |v: &[f64]| [50.0, 90.0, 99.0].map(|p| percentile(v, p) * 1e3);
    let (pf, pl) = (pct(first), pct(last));
    let s1 = stats[1].1;
    let sn = stats.last().unwrap().1;
    // Memory that rises while the allocator and RustDDS's bounded caches warm up, then
    // stays, is not a leak; a leak keeps rising: the second half of the run must be flat.
    let half = stats[stats.len() / 2].1;
    println!(
        "soak: {frames} frames {w}x{h} in {wall:.0} s ({:.0}/s), {} outputs, {lost} lost; \
         latency p50/p90/p99 first 1000 {:.2}/{:.2}/{:.2} ms, last 1000 {:.2}/{:.2}/{:.2} ms; \
         RSS at 1000 frames {} KiB, at {} {} KiB, at {frames} {} KiB, VmHWM {} KiB; threads {} -> {}, \
         fds {} -> {}, sockets {} -> {}; node frames_out {}, dropped {}",
        frames as f64 / wall,
        probe.odom_count() - base,
        pf[0],
        pf[1],
        pf[2],
        pl[0],
        pl[1],
        pl[2],
        s1.rss_kb,
        stats[stats.len() / 2].0,
        half.rss_kb,
        sn.rss_kb,
        sn.hwm_kb,
        s1.threads,
        sn.threads,
        s1.fds,
        sn.fds,
        s1.sockets,
        sn.sockets,
        diag(&d, "frames_out"),
        dropped_total(&d),
    );
    for (i, s) in &stats {
        println!(
            "soak: after {i:>5} frames RSS {} KiB threads {} fds {}",
            s.rss_kb, s.threads, s.fds
        );
    }
    assert!(lost <= 10, "{lost} frames without output");
    assert!(
        sn.rss_kb as f64 <= 1.05 * half.rss_kb as f64,
        "memory grows in the second half: {} -> {} KiB",
        half.rss_kb,
        sn.rss_kb
    );
    assert_eq!(sn.threads, s1.threads, "threads leak");
    assert!(sn.fds <= s1.fds + 2, "fds leak: {} -> {}", s1.fds, sn.fds);
    assert_eq!(sn.sockets, s1.sockets, "sockets leak");
    // Stable latency: the last thousand no slower than twice the first (+2 ms of jitter).
    for k in 0..3 {
        assert!(
            pl[k] <= 2.0 * pf[k] + 2.0,
            "latency drifts: {pf:?} -> {pl:?} ms"
        );
    }
    assert!(node.is_running());
    node.signal("TERM");
    wait_until(Duration::from_secs(30), "exit", || !node.is_running());
}
