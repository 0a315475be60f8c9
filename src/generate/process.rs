//! What the OS says of this process: CPU time and peak resident memory (Linux `/proc`), for
//! a run's summary line. Elsewhere the probes answer `None`.

use std::fs;
use std::time::Duration;

/// User + system CPU time of this process so far (Linux `/proc/self/stat`), if the OS tells.
pub fn process_cpu_time() -> Option<Duration> {
    /// Linux reports these times in USER_HZ ticks, 100 per second on every architecture.
    const TICKS_PER_SECOND: u64 = 100;
    let stat = fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 1000 / TICKS_PER_SECOND))
}

/// Peak resident set size of this process (Linux `VmHWM`), if the OS tells.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
