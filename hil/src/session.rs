//! One HIL run from start to file: the replay made (from the model or a CSV), the rig opened
//! (its mock modules behind one mock robot when they are mocks), the tick loop driven to the end
//! with every fault stopping every motor, and the model's parameters and the replay's origin
//! written into the recording.

use std::path::PathBuf;

use rig_clock::Clock;
use rig_daq::config::{RigConfig, Transport};
use rig_daq::daemon::{self, RecordOptions, RecordSummary, TickLoop, TickOutcome};
use rig_daq::recorder::SessionAttachment;

use rig_daq::command::{Commander, TickContext, WheelCommand};
use rig_daq::sample::{BodyState, Sample};

use crate::lockstep::{mock_plants, replay_from_csv, Replay, ReplayMove};
use crate::mock_robot::{MockRobot, MockRobotOptions};
use crate::params::Params;
use crate::trajectory::Trajectory;
use crate::{HilError, Result, Simulator};

/// Where the replayed commands come from.
#[derive(Clone, Debug)]
pub enum ReplaySource {
    /// The model's run along a path (`square`, `square-strafe` or a path file).
    Model {
        /// The path.
        path: String,
    },
    /// A CSV of per-wheel commands and, optionally, simulated currents.
    Csv(PathBuf),
}

/// What a HIL run is asked to do.
#[derive(Clone, Debug)]
pub struct HilRun {
    /// The model replayed (and the one the mock robot is built from).
    pub model: Params,
    /// Where the model's parameters came from (a file or `builtin:NAME`), for the metadata.
    pub model_origin: String,
    /// The parameter file's text, attached to the recording.
    pub model_text: String,
    /// Where the commands come from.
    pub replay: ReplaySource,
    /// The mock robot behind the mock modules; `None` keeps each module's own DC motor.
    /// Ignored (with a note) on a rig that has real modules.
    pub robot: Option<MockRobotOptions>,
    /// The recording's options (output folder, clock, stop flag, ...). Its `duration` is set to
    /// the replay's length and `stop_on_fault` is always on.
    pub record: RecordOptions,
}

/// What a HIL run did.
#[derive(Debug)]
pub struct HilOutcome {
    /// The recording's summary (files, samples, stop cause).
    pub summary: RecordSummary,
    /// What was replayed.
    pub replay: Replay,
    /// The mock robot, if one was behind the modules (its pose at the end, ...).
    pub robot: Option<MockRobot>,
}

impl HilRun {
    /// A run of `model` (a file or a built-in name) along `path`, with the default mock robot.
    pub fn of_model(model: &str, path: &str) -> Result<HilRun> {
        let params = Params::load(model)?;
        let text = match Params::builtin_toml(model) {
            Some(t) => t.to_string(),
            None => std::fs::read_to_string(model).map_err(|source| HilError::Io {
                path: model.into(),
                source,
            })?,
        };
        let origin = if Params::builtin_toml(model).is_some() {
            format!("builtin:{model}")
        } else {
            model.to_string()
        };
        Ok(HilRun {
            model: params,
            model_origin: origin,
            model_text: text,
            replay: ReplaySource::Model {
                path: path.to_string(),
            },
            robot: Some(MockRobotOptions::default()),
            record: RecordOptions::default(),
        })
    }
}

/// Make the replay for `config`'s wheels.
pub fn make_replay(config: &RigConfig, run: &HilRun) -> Result<Replay> {
    let wheels: Vec<u32> = config.wheels.iter().map(|w| w.n).collect();
    match &run.replay {
        ReplaySource::Model { path } => {
            let trajectory = Trajectory::load(path, &run.model)?;
            let series = Simulator::new(&run.model, &trajectory)?.run()?;
            Replay::from_series(&series, &trajectory, config.period, &wheels)
        }
        ReplaySource::Csv(path) => replay_from_csv(path, config.period, &wheels),
    }
}

/// What a HIL run writes into its recording's metadata, apart from the replay itself.
#[derive(Clone, Debug)]
pub struct HilMeta {
    /// Where the model's parameters came from.
    pub model_origin: String,
    /// The model's name.
    pub model_name: String,
    /// The parameter file's text.
    pub model_text: String,
    /// Where the commands come from.
    pub replay: ReplaySource,
    /// The mock robot's options, if one is asked for.
    pub robot: Option<MockRobotOptions>,
}

fn run_meta(run: &HilRun) -> HilMeta {
    HilMeta {
        model_origin: run.model_origin.clone(),
        model_name: run.model.name.clone(),
        model_text: run.model_text.clone(),
        replay: run.replay.clone(),
        robot: run.robot.clone(),
    }
}

impl HilRun {
    /// What this run writes into its recording's metadata.
    pub fn meta(&self) -> HilMeta {
        run_meta(self)
    }
}

/// The session metadata (key, value) and attachments of a HIL run's recording: the replay's
/// origin and length, the model, the mock robot (`mock_robot`: one is behind the modules),
/// each move as `hil.move.N = KIND FIRST_TICK TICKS` with the replay's tick 0 at the loop's
/// tick `first_tick`, the model's parameter file, the mock robot's own parameter file
/// (`mock-robot.toml`, when it has one) and a replayed CSV.
pub fn session_metadata(
    run: &HilMeta,
    replay: &Replay,
    mock_robot: bool,
    first_tick: u64,
) -> (Vec<(String, String)>, Vec<SessionAttachment>) {
    let mut extra = vec![
        ("hil.replay".to_string(), replay.origin.clone()),
        ("hil.model".to_string(), run.model_origin.clone()),
        ("hil.model_name".to_string(), run.model_name.clone()),
        ("hil.ticks".to_string(), replay.len().to_string()),
        (
            "hil.path".to_string(),
            match &run.replay {
                ReplaySource::Model { path } => path.clone(),
                ReplaySource::Csv(p) => p.display().to_string(),
            },
        ),
        (
            "hil.mock_robot".to_string(),
            run.robot
                .as_ref()
                .filter(|_| mock_robot)
                .map_or_else(|| "none".to_string(), |o| format!("{o:?}")),
        ),
    ];
    if first_tick > 0 {
        extra.push(("hil.first_tick".to_string(), first_tick.to_string()));
    }
    // The path's moves, so a reader finds the segments without the model.
    for (i, m) in replay.moves.iter().enumerate() {
        extra.push((
            format!("hil.move.{}", i + 1),
            format!(
                "{} {} {}",
                m.kind.name(),
                m.first_tick + first_tick,
                m.ticks
            ),
        ));
    }
    let mut attachments = vec![SessionAttachment {
        name: "model.toml".to_string(),
        media_type: "application/toml".to_string(),
        data: run.model_text.clone().into_bytes(),
    }];
    if let Some(own) = run
        .robot
        .as_ref()
        .filter(|_| mock_robot)
        .and_then(|o| o.own_params.as_ref())
    {
        attachments.push(SessionAttachment {
            name: "mock-robot.toml".to_string(),
            media_type: "application/toml".to_string(),
            data: own.text.clone().into_bytes(),
        });
    }
    if let ReplaySource::Csv(path) = &run.replay {
        if let Ok(data) = std::fs::read(path) {
            attachments.push(SessionAttachment {
                name: "replay.csv".to_string(),
                media_type: "text/csv".to_string(),
                data,
            });
        }
    }
    (extra, attachments)
}

/// Where a HIL run is, handed to [`run_hil_with`]'s hook after every tick (for a progress bar).
#[derive(Clone, Copy, Debug)]
pub struct HilProgress<'a> {
    /// The tick just run.
    pub tick: u64,
    /// Ticks the replay lasts.
    pub ticks: u64,
    /// The tick period.
    pub period: std::time::Duration,
    /// The move tick falls in, with its number (1-based), if the replay has moves.
    pub current_move: Option<(usize, &'a ReplayMove)>,
    /// Moves in the replay.
    pub moves: usize,
}

/// The replay, noting the tick it was last asked for.
struct Watched<'a> {
    replay: &'a mut Replay,
    tick: Option<u64>,
}

impl Commander for Watched<'_> {
    fn command(&mut self, tick: &TickContext, out: &mut [WheelCommand], extra: &mut Vec<Sample>) {
        self.tick = Some(tick.index);
        self.replay.command(tick, out, extra);
    }

    fn finished(&self, tick: &TickContext) -> bool {
        self.replay.finished(tick)
    }

    fn describe(&self, tick: &TickContext) -> Option<String> {
        self.replay.describe(tick)
    }

    fn body(&self, tick: &TickContext) -> Option<BodyState> {
        self.replay.body(tick)
    }
}

/// Run `run` on `config`'s rig on `clock`: see the module docs. The replay is made (and a bad
/// CSV refused) before any device is opened, so no motor turns on a bad input.
pub fn run_hil(config: &RigConfig, clock: Clock, run: HilRun) -> Result<HilOutcome> {
    run_hil_with(config, clock, run, &mut |_| {})
}

/// [`run_hil`], calling `progress` after every tick (on the tick thread: keep it short).
pub fn run_hil_with(
    config: &RigConfig,
    clock: Clock,
    run: HilRun,
    progress: &mut dyn FnMut(&HilProgress<'_>),
) -> Result<HilOutcome> {
    let mut replay = make_replay(config, &run)?;
    if replay.is_empty() {
        return Err(HilError::Invalid(format!(
            "{}: nothing to replay",
            replay.origin
        )));
    }
    let all_mock = !config.modules.is_empty()
        && config
            .modules
            .iter()
            .all(|m| matches!(m.transport, Transport::Mock { .. }));
    let (robot, plants) = match (&run.robot, all_mock) {
        (Some(options), true) => {
            let (robot, plants) = mock_plants(config, &run.model, options.clone())?;
            (Some(robot), plants)
        }
        (Some(_), false) => {
            tracing::info!("the rig has real drive modules: no mock robot");
            (None, Default::default())
        }
        (None, _) => (None, Default::default()),
    };
    let rig = daemon::open_rig_with(config, clock, plants)?;
    let meta = run_meta(&run);
    let mut record = run.record;
    record.duration = Some(replay.duration(config.period));
    record.stop_on_fault = true;
    let (extra, attachments) = session_metadata(&meta, &replay, robot.is_some(), 0);
    record.session_extra.extend(extra);
    record.attachments.extend(attachments);
    let mut tick_loop = TickLoop::open(config, rig, record)?;
    let ticks = replay.len() as u64;
    let mut watched = Watched {
        replay: &mut replay,
        tick: None,
    };
    while tick_loop.tick(&mut watched) == TickOutcome::Continue {
        if let Some(tick) = watched.tick {
            progress(&HilProgress {
                tick,
                ticks,
                period: config.period,
                current_move: watched.replay.move_at(tick),
                moves: watched.replay.moves.len(),
            });
        }
    }
    let summary = tick_loop.finish()?;
    Ok(HilOutcome {
        summary,
        replay,
        robot,
    })
}
