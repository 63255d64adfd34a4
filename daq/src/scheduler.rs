//! The tick scheduler: absolute deadlines on the rig's clock, lateness histogram, overruns, gaps.
//!
//! Tick `k` is due at `start + k · period`. [`Scheduler::wait_next`] sleeps to that absolute
//! deadline (never "sleep one period", which drifts), on a monotonic clock finishing with a spin
//! so the wake-up lands within a microsecond or so of the deadline. How long it spins is a
//! [`Wait`]: by default it learns how late the OS wakes it ([`SpinLearner`]) and spins just that
//! long; a fixed spin and plain sleeping stay selectable. Each tick's lateness goes into an HDR
//! histogram; the time spun and each tick's work ([`Scheduler::tick_done`]) are the tick's CPU
//! cost in [`TimingStats`].
//!
//! When `wait_next` is called after a deadline has already passed, the previous tick overran: that
//! is counted. When one or more whole periods passed, their ticks are *missed*: the scheduler
//! jumps to the latest due tick, reports the skipped ones in [`Tick::missed_before`] and counts a
//! gap. Tick indices therefore always mean wall time on the clock; a missed tick is never papered
//! over by firing it late.
//!
//! ```
//! use std::time::Duration;
//! use rig_clock::Clock;
//! use rig_daq::scheduler::{Scheduler, SchedulerOptions};
//!
//! let clock = Clock::virtual_clock();
//! let mut s = Scheduler::new(clock.clone(), Duration::from_millis(5), SchedulerOptions::default())
//!     .unwrap();
//! assert_eq!(s.wait_next().index, 0);
//! clock.advance(Duration::from_millis(17)); // a slow tick: 3.4 periods of work
//! let t = s.wait_next();
//! assert_eq!((t.index, t.missed_before), (3, 2)); // ticks 1 and 2 are a gap
//! assert_eq!(s.stats().missed, 2);
//! ```
//!
//! [`request_realtime`] asks Linux for `SCHED_FIFO` and `mlockall` and says (one warning line)
//! what it could not get.

mod spin;

use std::fmt;
use std::time::Duration;

use hdrhistogram::Histogram;
use rig_clock::Clock;

use crate::error::{Error, Result};

pub use spin::{AdaptiveOptions, SpinLearner};

/// How the scheduler waits for a deadline on a monotonic clock (a virtual clock jumps).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wait {
    /// Sleep to the deadline only: the OS's wake-up latency (~0.13 ms at the median here) is the
    /// tick's lateness. No CPU spent waiting.
    Sleep,
    /// Sleep until `deadline − spin`, then spin on the clock (rig's wait before the adaptive
    /// spin: 200 µs).
    FixedSpin(Duration),
    /// Learn the wake-up latency and sleep until `deadline − (its quantile + margin)`, then
    /// spin (see [`SpinLearner`]).
    Adaptive(AdaptiveOptions),
}

impl Default for Wait {
    fn default() -> Self {
        Wait::Adaptive(AdaptiveOptions::default())
    }
}

impl fmt::Display for Wait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Wait::Sleep => write!(f, "sleep"),
            Wait::FixedSpin(d) => write!(f, "fixed {} µs spin", d.as_micros()),
            Wait::Adaptive(o) => write!(
                f,
                "adaptive spin (p{} + {} µs, ≤ {} µs)",
                o.quantile * 100.0,
                o.margin.as_micros(),
                o.max_spin.as_micros()
            ),
        }
    }
}

/// How the scheduler waits (by default: the adaptive spin, tick 0 one period from now).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SchedulerOptions {
    /// How to wait for each deadline on a monotonic clock.
    pub wait: Wait,
    /// The clock time of tick 0; `None`: one period after the scheduler is made.
    pub start: Option<Duration>,
}

/// What the scheduler blocks and spins with: the OS ([`OsSleeper`]), or in tests a fake whose
/// wake-ups come as late as the test says, on a virtual clock.
pub trait Sleeper: Send + fmt::Debug {
    /// Block until `clock` reads at least `t`; the wake-up may come late.
    fn sleep_until(&mut self, clock: &Clock, t: Duration);

    /// Busy-wait until `clock` reads at least `t` (a virtual clock jumps there).
    fn spin_until(&mut self, clock: &Clock, t: Duration) {
        if clock.is_virtual() {
            clock.sleep_until(t);
            return;
        }
        while clock.now() < t {
            std::hint::spin_loop();
        }
    }
}

/// Sleeps with the clock's own sleep (`std::thread::sleep` on a monotonic clock).
#[derive(Clone, Copy, Debug, Default)]
pub struct OsSleeper;

impl Sleeper for OsSleeper {
    fn sleep_until(&mut self, clock: &Clock, t: Duration) {
        clock.sleep_until(t);
    }
}

/// CPU time the calling thread has used so far (`CLOCK_THREAD_CPUTIME_ID`), for a tick's CPU
/// cost; `None` where the OS does not tell it.
pub fn thread_cpu_time() -> Option<Duration> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer and reads nothing else.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    (r == 0).then(|| Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32))
}

/// One tick handed out by [`Scheduler::wait_next`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// The tick number `k`: its deadline is `start + k · period`.
    pub index: u64,
    /// The absolute deadline on the clock.
    pub deadline: Duration,
    /// How late the scheduler returned, behind the deadline.
    pub lateness: Duration,
    /// Ticks skipped just before this one because their deadlines had passed by more than a
    /// period (a gap); 0 normally.
    pub missed_before: u64,
}

impl Tick {
    /// The gap before this tick, if any ticks were missed.
    pub fn gap(&self) -> Option<Gap> {
        (self.missed_before > 0).then(|| Gap {
            first_tick: self.index - self.missed_before,
            missed: self.missed_before,
        })
    }
}

/// A run of missed ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gap {
    /// The first tick that did not happen.
    pub first_tick: u64,
    /// How many consecutive ticks did not happen.
    pub missed: u64,
}

/// Timing of the ticks so far.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimingStats {
    /// The tick period.
    pub period: Duration,
    /// Ticks handed out.
    pub ticks: u64,
    /// Ticks whose `wait_next` began after their deadline (the previous tick's work overran).
    pub overruns: u64,
    /// Ticks skipped altogether.
    pub missed: u64,
    /// Runs of skipped ticks.
    pub gaps: u64,
    /// Median lateness.
    pub lateness_p50: Duration,
    /// 99th percentile lateness.
    pub lateness_p99: Duration,
    /// 99.9th percentile lateness.
    pub lateness_p999: Duration,
    /// Largest lateness.
    pub lateness_max: Duration,
    /// Time spun before deadlines, all ticks together: the waiting's CPU cost.
    pub spin_total: Duration,
    /// The spin the scheduler uses now (learned, fixed, or zero).
    pub spin_now: Duration,
    /// Ticks whose work was measured ([`Scheduler::tick_done`]).
    pub worked: u64,
    /// Mean work of a tick: from its hand-out to [`Scheduler::tick_done`].
    pub work_mean: Duration,
    /// 99th percentile of a tick's work.
    pub work_p99: Duration,
    /// Longest work of a tick.
    pub work_max: Duration,
}

impl TimingStats {
    /// Mean time spun per tick.
    pub fn spin_per_tick(&self) -> Duration {
        self.spin_total / u32::try_from(self.ticks.max(1)).unwrap_or(u32::MAX)
    }

    /// The share of a core spent spinning: time spun over the ticks' time (ticks × period).
    pub fn spin_fraction(&self) -> f64 {
        let span = self.period.as_secs_f64() * self.ticks as f64;
        if span > 0.0 {
            self.spin_total.as_secs_f64() / span
        } else {
            0.0
        }
    }
}

/// Hands out ticks at absolute deadlines on a [`Clock`].
#[derive(Debug)]
pub struct Scheduler {
    clock: Clock,
    period: Duration,
    options: SchedulerOptions,
    /// `None`: the clock's own sleep, and on a virtual clock a plain jump (no spin at all).
    sleeper: Option<Box<dyn Sleeper>>,
    learner: Option<SpinLearner>,
    start: Duration,
    next_index: u64,
    ticks: u64,
    overruns: u64,
    missed: u64,
    gaps: u64,
    lateness_ns: Histogram<u64>,
    spin_total: Duration,
    last_spin: Duration,
    last: Option<Tick>,
    /// When the current tick was handed out, until [`Scheduler::tick_done`].
    handed_out: Option<Duration>,
    work_ns: Histogram<u64>,
    work_total: Duration,
}

/// Largest lateness the histogram resolves (larger values count as this).
const MAX_LATENESS_NS: u64 = 60_000_000_000;

impl Scheduler {
    /// A scheduler ticking every `period` on `clock`. Fails on a zero period.
    pub fn new(clock: Clock, period: Duration, options: SchedulerOptions) -> Result<Self> {
        Self::build(clock, period, options, None)
    }

    /// A scheduler that sleeps and spins with `sleeper` (a fake in tests: on a virtual clock
    /// it then goes through the same sleep, learn and spin steps as on the real one).
    pub fn with_sleeper(
        clock: Clock,
        period: Duration,
        options: SchedulerOptions,
        sleeper: Box<dyn Sleeper>,
    ) -> Result<Self> {
        Self::build(clock, period, options, Some(sleeper))
    }

    fn build(
        clock: Clock,
        period: Duration,
        options: SchedulerOptions,
        sleeper: Option<Box<dyn Sleeper>>,
    ) -> Result<Self> {
        if period.is_zero() {
            return Err(Error::ZeroPeriod);
        }
        let start = options.start.unwrap_or_else(|| clock.now() + period);
        // 3 significant digits: 1 µs resolution at 1 ms, 0.1 % everywhere.
        let histogram = || {
            Histogram::new_with_bounds(1, MAX_LATENESS_NS, 3)
                .map_err(|e| Error::Histogram(e.to_string()))
        };
        let mut s = Scheduler {
            clock,
            period,
            options,
            sleeper,
            learner: None,
            start,
            next_index: 0,
            ticks: 0,
            overruns: 0,
            missed: 0,
            gaps: 0,
            lateness_ns: histogram()?,
            spin_total: Duration::ZERO,
            last_spin: Duration::ZERO,
            last: None,
            handed_out: None,
            work_ns: histogram()?,
            work_total: Duration::ZERO,
        };
        s.set_wait(options.wait);
        Ok(s)
    }

    /// Wait differently from the next tick on. An adaptive spin with the same options keeps
    /// what it learned.
    pub fn set_wait(&mut self, wait: Wait) {
        self.options.wait = wait;
        if let Wait::Adaptive(mut o) = wait {
            // Never spin more than half a period, whatever the options say.
            o.max_spin = o.max_spin.min(self.period / 2);
            o.min_spin = o.min_spin.min(o.max_spin);
            if self.learner.as_ref().map(SpinLearner::options) != Some(&o) {
                self.learner = Some(SpinLearner::new(o));
            }
        }
    }

    /// Sleep and spin with `sleeper` from the next tick on.
    pub fn set_sleeper(&mut self, sleeper: Box<dyn Sleeper>) {
        self.sleeper = Some(sleeper);
    }

    /// How it waits now.
    pub fn wait(&self) -> Wait {
        self.options.wait
    }

    /// The adaptive spin's learner (present once an adaptive wait was chosen).
    pub fn learner(&self) -> Option<&SpinLearner> {
        self.learner.as_ref()
    }

    /// The tick handed out last.
    pub fn last_tick(&self) -> Option<Tick> {
        self.last
    }

    /// How long it spun before the last tick's deadline.
    pub fn last_spin(&self) -> Duration {
        self.last_spin
    }

    /// The tick handed out last is done: its work (the time since [`Scheduler::wait_next`]
    /// returned it) goes into the work statistics. Once per tick; a second call does nothing.
    pub fn tick_done(&mut self) {
        if let Some(at) = self.handed_out.take() {
            let worked = self.clock.now().saturating_sub(at);
            self.work_total += worked;
            let ns = u64::try_from(worked.as_nanos()).unwrap_or(u64::MAX);
            self.work_ns.saturating_record(ns.clamp(1, MAX_LATENESS_NS));
        }
    }

    /// The spin before the next deadline.
    fn spin_now(&self) -> Duration {
        match self.options.wait {
            Wait::Sleep => Duration::ZERO,
            Wait::FixedSpin(d) => d,
            Wait::Adaptive(_) => self.learner.as_ref().map_or(Duration::ZERO, |l| l.spin()),
        }
    }

    /// The tick period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// The clock the scheduler runs on.
    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    fn deadline_of(&self, index: u64) -> Duration {
        let ns = self.period.as_nanos().saturating_mul(u128::from(index));
        self.start + Duration::from_nanos(u64::try_from(ns).unwrap_or(u64::MAX))
    }

    /// Wait for the next tick and return it. Never returns early; if deadlines passed while the
    /// caller worked, returns at once with the overrun (and any gap) counted.
    pub fn wait_next(&mut self) -> Tick {
        self.last_spin = Duration::ZERO;
        let mut index = self.next_index;
        let mut deadline = self.deadline_of(index);
        let now = self.clock.now();
        let mut missed_before = 0;
        let lateness = if now > deadline {
            self.overruns += 1;
            let behind_ns = (now - deadline).as_nanos();
            let whole = u64::try_from(behind_ns / self.period.as_nanos()).unwrap_or(u64::MAX);
            if whole > 0 {
                missed_before = whole;
                index += whole;
                deadline = self.deadline_of(index);
                self.missed += whole;
                self.gaps += 1;
            }
            now.saturating_sub(deadline)
        } else {
            self.sleep_to(deadline);
            self.clock.now().saturating_sub(deadline)
        };
        let ns = u64::try_from(lateness.as_nanos()).unwrap_or(u64::MAX);
        self.lateness_ns.saturating_record(ns.min(MAX_LATENESS_NS));
        self.ticks += 1;
        self.next_index = index + 1;
        self.handed_out = Some(self.clock.now());
        let tick = Tick {
            index,
            deadline,
            lateness,
            missed_before,
        };
        self.last = Some(tick);
        tick
    }

    fn sleep_to(&mut self, deadline: Duration) {
        if self.sleeper.is_none() {
            if self.clock.is_virtual() {
                self.clock.sleep_until(deadline);
                return;
            }
            // The OS sleeper, made on first use so a virtual clock never holds one.
            self.sleeper = Some(Box::new(OsSleeper));
        }
        let spin = self.spin_now();
        let Some(sleeper) = self.sleeper.as_mut() else {
            return;
        };
        let target = deadline.saturating_sub(spin);
        if self.clock.now() < target {
            sleeper.sleep_until(&self.clock, target);
            if let (Wait::Adaptive(_), Some(l)) = (self.options.wait, self.learner.as_mut()) {
                // How late the OS woke us: what the next spins must cover.
                l.observe(self.clock.now().saturating_sub(target));
            }
        }
        // The last stretch on the CPU (also if a sleep returned early: never hand out early).
        let from = self.clock.now();
        if from < deadline {
            sleeper.spin_until(&self.clock, deadline);
            let spun = self.clock.now().saturating_sub(from);
            self.last_spin = spun;
            self.spin_total += spun;
        }
    }

    /// Timing so far.
    pub fn stats(&self) -> TimingStats {
        let q = |p: f64| Duration::from_nanos(self.lateness_ns.value_at_quantile(p));
        TimingStats {
            period: self.period,
            ticks: self.ticks,
            overruns: self.overruns,
            missed: self.missed,
            gaps: self.gaps,
            lateness_p50: q(0.5),
            lateness_p99: q(0.99),
            lateness_p999: q(0.999),
            lateness_max: Duration::from_nanos(self.lateness_ns.max()),
            spin_total: self.spin_total,
            spin_now: self.spin_now(),
            worked: self.work_ns.len(),
            work_mean: self.work_total
                / u32::try_from(self.work_ns.len().max(1)).unwrap_or(u32::MAX),
            work_p99: Duration::from_nanos(self.work_ns.value_at_quantile(0.99)),
            work_max: Duration::from_nanos(self.work_ns.max()),
        }
    }

    /// The lateness histogram, in nanoseconds.
    pub fn lateness_histogram(&self) -> &Histogram<u64> {
        &self.lateness_ns
    }
}

/// What [`request_realtime`] obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RealtimeGrant {
    /// The `SCHED_FIFO` priority granted to the calling thread, if any.
    pub fifo_priority: Option<i32>,
    /// True when `mlockall(MCL_CURRENT | MCL_FUTURE)` succeeded (no page faults in the loop).
    pub memory_locked: bool,
}

/// Ask for `SCHED_FIFO` at `priority` (1…99) for the calling thread and lock all memory.
///
/// Logs one `warn!` line naming what was refused and why (usually EPERM without
/// `CAP_SYS_NICE`/`CAP_IPC_LOCK` or an rlimit); the loop then still runs, with more lateness.
pub fn request_realtime(priority: i32) -> RealtimeGrant {
    let priority = priority.clamp(1, 99);
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain syscall on the calling thread (pid 0) with a valid, initialised sched_param.
    let fifo_rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    let fifo_err = (fifo_rc != 0).then(std::io::Error::last_os_error);
    // SAFETY: plain syscall with constant flags; touches no memory of ours.
    let lock_rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    let lock_err = (lock_rc != 0).then(std::io::Error::last_os_error);
    let mut refused = Vec::new();
    if let Some(e) = &fifo_err {
        refused.push(format!("SCHED_FIFO {priority} ({e})"));
    }
    if let Some(e) = &lock_err {
        refused.push(format!("mlockall ({e})"));
    }
    if !refused.is_empty() {
        tracing::warn!(
            "realtime not granted: {}; ticks will be later",
            refused.join(", ")
        );
    }
    RealtimeGrant {
        fifo_priority: fifo_err.is_none().then_some(priority),
        memory_locked: lock_err.is_none(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(5);

    #[test]
    fn zero_period_is_refused() {
        let e = Scheduler::new(Clock::virtual_clock(), Duration::ZERO, Default::default());
        assert!(matches!(e, Err(Error::ZeroPeriod)));
    }

    #[test]
    fn virtual_ticks_land_exactly_on_deadlines() {
        let clock = Clock::virtual_clock();
        let mut s = Scheduler::new(clock.clone(), P, SchedulerOptions::default()).unwrap();
        for k in 0..100u64 {
            let t = s.wait_next();
            assert_eq!(t.index, k);
            assert_eq!(t.deadline, P * (k as u32 + 1));
            assert_eq!(clock.now(), t.deadline);
            assert_eq!(t.lateness, Duration::ZERO);
        }
        let st = s.stats();
        assert_eq!((st.ticks, st.overruns, st.missed, st.gaps), (100, 0, 0, 0));
        assert_eq!(st.lateness_max, Duration::ZERO);
    }

    #[test]
    fn late_but_within_a_period_is_an_overrun_not_a_gap() {
        let clock = Clock::virtual_clock();
        let start = Some(Duration::from_millis(100));
        let mut s = Scheduler::new(
            clock.clone(),
            P,
            SchedulerOptions {
                start,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.wait_next().deadline, Duration::from_millis(100));
        clock.advance(Duration::from_micros(6_300)); // 1.3 ms past tick 1's deadline
        let t = s.wait_next();
        assert_eq!((t.index, t.missed_before), (1, 0));
        assert_eq!(t.lateness, Duration::from_micros(1_300));
        assert_eq!(t.gap(), None);
        let st = s.stats();
        assert_eq!((st.overruns, st.missed, st.gaps), (1, 0, 0));
        // The histogram holds 0 and 1.3 ms: max within hdr's 0.1 %.
        assert!(st.lateness_max.as_micros().abs_diff(1_300) <= 2);
    }

    /// Wakes `late` behind every time asked for, on a virtual clock, and remembers the times.
    #[derive(Debug)]
    struct LateSleeper {
        late: Vec<Duration>,
        asked: std::sync::Arc<std::sync::Mutex<Vec<Duration>>>,
    }

    impl Sleeper for LateSleeper {
        fn sleep_until(&mut self, clock: &Clock, t: Duration) {
            let mut asked = self.asked.lock().unwrap();
            let late = self.late[asked.len() % self.late.len()];
            asked.push(t);
            clock.sleep_until(t + late);
        }
    }

    type Asked = std::sync::Arc<std::sync::Mutex<Vec<Duration>>>;

    fn faked(wait: Wait, late: &[u64]) -> (Clock, Scheduler, Asked) {
        let clock = Clock::virtual_clock();
        let asked = Asked::default();
        let sleeper = LateSleeper {
            late: late.iter().map(|&us| Duration::from_micros(us)).collect(),
            asked: asked.clone(),
        };
        let options = SchedulerOptions { wait, start: None };
        let s = Scheduler::with_sleeper(clock.clone(), P, options, Box::new(sleeper)).unwrap();
        (clock, s, asked)
    }

    const US: Duration = Duration::from_micros(1);

    #[test]
    fn adaptive_spin_learns_the_wake_up_latency_and_spins_only_that_long() {
        // The OS wakes 130 µs late every time; the first 50 wake-ups (the warm-up) spin 1 ms.
        let (clock, mut s, asked) = faked(Wait::default(), &[130]);
        for k in 0..250u64 {
            let t = s.wait_next();
            assert_eq!(t.lateness, Duration::ZERO, "tick {k}");
            assert_eq!(clock.now(), t.deadline);
            let spin = if k < 50 { 1_000 } else { 185 };
            assert_eq!(asked.lock().unwrap()[k as usize], t.deadline - spin * US);
            // Spun: the spin less the 130 µs the OS was late.
            assert_eq!(s.last_spin(), (spin - 130) * US, "tick {k}");
            clock.advance(Duration::from_micros(400)); // the tick's work
            s.tick_done();
        }
        let st = s.stats();
        assert_eq!(st.spin_now, 185 * US);
        assert_eq!(st.spin_total, 870 * US * 50 + 55 * US * 200);
        assert_eq!(st.spin_per_tick(), Duration::from_nanos(218_000));
        assert!((st.spin_fraction() - 0.0436).abs() < 1e-12);
        assert_eq!(st.worked, 250);
        assert_eq!(st.work_mean, 400 * US);
        assert!(st.work_p99.abs_diff(400 * US) <= US);
        assert_eq!(s.learner().map(SpinLearner::observed), Some(250));
    }

    #[test]
    fn a_fixed_spin_shorter_than_the_wake_up_latency_makes_every_tick_late() {
        let (_, mut s, asked) = faked(Wait::FixedSpin(200 * US), &[300]);
        for _ in 0..100 {
            let t = s.wait_next();
            assert_eq!(t.lateness, 100 * US);
            assert_eq!(s.last_spin(), Duration::ZERO);
            s.tick_done();
        }
        assert_eq!(asked.lock().unwrap()[99], P * 100 - 200 * US);
        let st = s.stats();
        assert!(st.lateness_p50.abs_diff(100 * US) <= US);
        assert_eq!((st.spin_total, st.spin_now), (Duration::ZERO, 200 * US));
        // The adaptive spin, same wake-ups, from the 51st tick on: on time, 53 µs spun.
        let (_, mut s, _) = faked(Wait::default(), &[300]);
        let late: Vec<Duration> = (0..100).map(|_| s.wait_next().lateness).collect();
        assert!(late.iter().all(|l| l.is_zero()), "{late:?}");
        assert_eq!(s.last_spin(), 53 * US); // 300 µs → 303 µs + 50 µs − 300 µs
    }

    #[test]
    fn plain_sleep_spins_nothing_and_the_wake_up_latency_is_the_lateness() {
        let (_, mut s, asked) = faked(Wait::Sleep, &[120, 160]);
        let late: Vec<u128> = (0..4).map(|_| s.wait_next().lateness.as_micros()).collect();
        assert_eq!(late, [120, 160, 120, 160]);
        assert_eq!(asked.lock().unwrap()[..2], [P, P * 2]);
        let st = s.stats();
        assert_eq!(
            (st.spin_total, st.spin_now),
            (Duration::ZERO, Duration::ZERO)
        );
        assert_eq!(st.spin_fraction(), 0.0);
    }

    #[test]
    fn a_burst_of_late_wake_ups_is_caught_up_with_within_six_ticks() {
        // 1 000 quiet wake-ups at 80 µs, then the host stalls: 2 ms late, for 200 ticks.
        let late: Vec<u64> = (0..1_200)
            .map(|k| if k < 1_000 { 80 } else { 2_000 })
            .collect();
        let (_, mut s, _) = faked(Wait::default(), &late);
        let ticks: Vec<Tick> = (0..1_200).map(|_| s.wait_next()).collect();
        assert!(ticks[50..1_000].iter().all(|t| t.lateness.is_zero()));
        // 0.995 of the 1 006 wake-ups known by then lets 5 through; the 6th raises the spin to
        // its 2 ms ceiling: the rest of the burst is on time (the OS 2 ms late, the spin 2 ms).
        let late_in_burst = ticks[1_000..]
            .iter()
            .filter(|t| !t.lateness.is_zero())
            .count();
        assert_eq!(late_in_burst, 6);
        assert_eq!(s.stats().spin_now, Duration::from_millis(2));
    }

    #[test]
    fn switching_the_wait_keeps_what_the_adaptive_spin_learned() {
        let (_, mut s, _) = faked(Wait::default(), &[90]);
        for _ in 0..60 {
            s.wait_next();
        }
        let learned = s.stats().spin_now;
        assert_eq!(learned, 141 * US); // 90 µs (its bucket's edge: 91 µs) + 50 µs
        s.set_wait(Wait::FixedSpin(200 * US));
        s.wait_next();
        assert_eq!(s.stats().spin_now, 200 * US);
        s.set_wait(Wait::default());
        assert_eq!(s.stats().spin_now, learned);
        assert_eq!(s.learner().map(SpinLearner::observed), Some(60));
        // A spin that would take more than half the period is capped there.
        let (_, s, _) = faked(
            Wait::Adaptive(AdaptiveOptions {
                max_spin: Duration::from_millis(4),
                initial_spin: Duration::from_millis(4),
                ..AdaptiveOptions::default()
            }),
            &[0],
        );
        assert_eq!(s.stats().spin_now, P / 2);
    }

    #[test]
    fn a_virtual_clock_without_a_sleeper_jumps_and_spins_nothing() {
        let clock = Clock::virtual_clock();
        let mut s = Scheduler::new(clock.clone(), P, SchedulerOptions::default()).unwrap();
        for _ in 0..10 {
            s.wait_next();
            clock.advance(Duration::from_micros(700));
            s.tick_done();
            s.tick_done(); // a second call adds nothing
        }
        let st = s.stats();
        assert_eq!(st.spin_total, Duration::ZERO);
        assert_eq!((st.worked, st.work_mean), (10, 700 * US));
        assert_eq!(s.learner().map(SpinLearner::observed), Some(0));
    }
}
