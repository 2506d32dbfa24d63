//! Progress on stderr for a person at a terminal: the stage, a count and an ETA where the stage
//! has a count (the pass over the atlas: rows of every layer), a spinner where it has none (load,
//! unwrap). A stage that ends within about a second draws nothing, and nothing is ever drawn when
//! stderr is not a terminal or with `--quiet`; the summary line is printed either way.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How long a bake runs before the bar appears.
const DELAY: Duration = Duration::from_secs(1);

/// Where a reporter draws, made when it first draws.
pub type Target = Box<dyn FnOnce() -> ProgressDrawTarget + Send>;

/// A progress display; stages follow one another on one line.
pub struct Reporter {
    bar: ProgressBar,
}

/// Whether a reporter draws: on a terminal, unless asked to be quiet.
pub fn draws(quiet: bool, stderr_is_terminal: bool) -> bool {
    !quiet && stderr_is_terminal
}

impl Reporter {
    /// On stderr when it is a terminal and `quiet` is off, after [`DELAY`]; else hidden.
    pub fn stderr(quiet: bool) -> Self {
        let on = draws(quiet, std::io::IsTerminal::is_terminal(&std::io::stderr()));
        Self::new(on.then(|| Box::new(ProgressDrawTarget::stderr) as Target), DELAY)
    }

    /// Draws to `target` (if any) once `delay` has passed, unless finished before.
    pub fn new(target: Option<Target>, delay: Duration) -> Self {
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
        if let Some(target) = target {
            let bar = bar.clone();
            std::thread::spawn(move || {
                std::thread::sleep(delay);
                if !bar.is_finished() {
                    bar.set_draw_target(target());
                    bar.enable_steady_tick(Duration::from_millis(120));
                }
            });
        }
        Reporter { bar }
    }

    /// A new stage of `total` steps (`None`: a spinner).
    pub fn stage(&mut self, name: &str, total: Option<u64>) {
        let style = match total {
            Some(_) => ProgressStyle::with_template("{msg:>8} [{bar:30}] {pos}/{len} {elapsed}, {eta} left")
                .expect("a valid template")
                .progress_chars("#>-"),
            None => ProgressStyle::with_template("{msg:>8} {spinner} {elapsed}").expect("a valid template"),
        };
        self.bar.set_style(style);
        self.bar.set_length(total.unwrap_or(0));
        self.bar.set_position(0);
        self.bar.set_message(name.to_string());
    }

    /// `done` steps of the stage are done.
    pub fn set(&mut self, done: u64) {
        self.bar.set_position(done);
    }

    /// Clears the line, so that what is printed next starts on a clean one.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Drop for Reporter {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A terminal that records what is written to it.
    #[derive(Debug, Clone, Default)]
    struct Screen(Arc<Mutex<String>>);

    impl indicatif::TermLike for Screen {
        fn width(&self) -> u16 {
            100
        }
        fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn write_line(&self, s: &str) -> std::io::Result<()> {
            self.0.lock().unwrap().push_str(&format!("{s}\n"));
            Ok(())
        }
        fn write_str(&self, s: &str) -> std::io::Result<()> {
            self.0.lock().unwrap().push_str(s);
            Ok(())
        }
        fn clear_line(&self) -> std::io::Result<()> {
            Ok(())
        }
        fn flush(&self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn on(screen: &Screen) -> Option<Target> {
        let s = screen.clone();
        Some(Box::new(move || ProgressDrawTarget::term_like(Box::new(s))))
    }

    #[test]
    fn a_terminal_sees_the_stage_the_count_and_the_time_left() {
        let screen = Screen::default();
        let mut r = Reporter::new(on(&screen), Duration::ZERO);
        r.stage("bake", Some(64));
        r.set(32);
        std::thread::sleep(Duration::from_millis(300)); // the delay thread, then the tick, draw
        let shown = screen.0.lock().unwrap().clone();
        assert!(shown.contains("bake") && shown.contains("32/64") && shown.contains("left"), "{shown:?}");
        r.stage("unwrap", None);
        std::thread::sleep(Duration::from_millis(300));
        assert!(screen.0.lock().unwrap().contains("unwrap"));
    }

    #[test]
    fn nothing_is_drawn_before_the_delay_nor_without_a_terminal() {
        let screen = Screen::default();
        let mut r = Reporter::new(on(&screen), Duration::from_secs(3600));
        r.stage("bake", Some(10));
        r.set(5);
        r.finish();
        assert_eq!(*screen.0.lock().unwrap(), "");
        assert!(!draws(false, false) && !draws(true, true) && draws(false, true));
    }
}
