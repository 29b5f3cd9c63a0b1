//! Progress of a `shoal bench` run on stderr: a bar on a terminal, plain numbered lines
//! otherwise (a CI log), one line per finished case.

use crate::records::CaseRecord;
use std::io::IsTerminal;
use std::time::Duration;

/// Progress on stderr: a bar on a terminal, plain lines otherwise.
pub struct CaseProgress {
    bar: Option<indicatif::ProgressBar>,
    total: usize,
    done: usize,
}

impl CaseProgress {
    /// Progress over `total` case runs.
    pub fn new(total: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} {msg}",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            b.enable_steady_tick(Duration::from_millis(200));
            b
        });
        Self {
            bar,
            total,
            done: 0,
        }
    }

    /// A case run starts.
    pub fn start(&self, label: &str) {
        match &self.bar {
            Some(b) => b.set_message(label.to_owned()),
            None => eprintln!("[{}/{}] {label} ...", self.done + 1, self.total),
        }
    }

    /// A case run ended with `r` after `wall_s` seconds.
    pub fn finish(&mut self, r: &CaseRecord, wall_s: f64) {
        self.done += 1;
        let line = finished_line(r, wall_s);
        match &self.bar {
            Some(b) => {
                b.println(line);
                b.inc(1);
            }
            None => eprintln!("[{}/{}] {line}", self.done, self.total),
        }
    }

    /// Every case ran: the bar goes away (the lines stay).
    pub fn end(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// The line printed for a finished case run.
fn finished_line(r: &CaseRecord, wall_s: f64) -> String {
    match &r.error {
        Some(e) => format!("{} N={} FAILED: {e}", r.transport, r.n),
        None => format!(
            "{} {} N={}: {:.0} ticks/s, p50 {:.1} us, p99 {:.1} us ({wall_s:.1} s)",
            r.mode, r.transport, r.n, r.ticks_per_s, r.p50_us, r.p99_us
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::Transport;
    use shoal_ipc::percentiles::Percentiles;

    #[test]
    fn a_finished_case_prints_its_rate_and_latency_or_its_failure() {
        let mut r = CaseRecord::lockstep(
            Transport::Uds,
            6,
            100,
            &Percentiles {
                count: 100,
                p50: 12.34,
                p99: 56.78,
                ..Default::default()
            },
        );
        r.ticks_per_s = 41_999.6;
        assert_eq!(
            finished_line(&r, 2.04),
            "lockstep uds N=6: 42000 ticks/s, p50 12.3 us, p99 56.8 us (2.0 s)"
        );
        r.error = Some("coordinator: no ready".into());
        assert_eq!(
            finished_line(&r, 0.25),
            "uds N=6 FAILED: coordinator: no ready"
        );
    }
}
