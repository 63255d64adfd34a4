//! Watching a running `rig record` (or `rig hil run`) over its live stream, read-only: each
//! snapshot becomes a one-tick [`Chunk`] and a [`Status`].

use std::path::Path;
use std::sync::mpsc::{self, Receiver};

use rig_daq::stream::{Message, Snapshot, StreamClient, StreamError};

use crate::update::{Chunk, Link, Motors, Status, Timing, Totals, Update};
use crate::view::View;

/// A stream being watched: its updates come from a reader thread.
pub struct Attached {
    rx: Receiver<Update>,
}

impl Attached {
    /// Connect to the stream at `socket` and wait for its first snapshot (it names the wheels):
    /// the watcher and a view of the recording.
    pub fn connect(socket: &Path) -> Result<(Attached, View), StreamError> {
        let mut client = StreamClient::connect(socket)?;
        let first = match client.next_message() {
            Some(Ok(Message::Snapshot(s))) => s,
            Some(Ok(Message::End { summary })) => {
                return Err(StreamError::Socket {
                    path: socket.to_path_buf(),
                    error: std::io::Error::other(format!(
                        "the recording has just finished: {summary}"
                    )),
                })
            }
            Some(Err(e)) => return Err(e),
            None => {
                return Err(StreamError::Socket {
                    path: socket.to_path_buf(),
                    error: std::io::ErrorKind::UnexpectedEof.into(),
                })
            }
        };
        let wheels: Vec<(u32, Option<f64>)> = first.wheels.iter().map(|w| (w.n, None)).collect();
        // Snapshots are 100 ms apart: the energies come from the stream's own totals (a rig
        // that sends none shows none), the mean and peak are over snapshots, not ticks.
        let mut view = View::new("recording", 0.1, first.supply_v.unwrap_or(0.0), &wheels);
        view.attached = Some(socket.display().to_string());
        view.totals_from_stream = true;
        for u in updates_of(&first) {
            view.apply(u);
        }
        let (tx, rx) = mpsc::channel();
        std::thread::Builder::new()
            .name("rig-tui-attach".into())
            .spawn(move || {
                while let Some(m) = client.next_message() {
                    match m {
                        Ok(Message::Snapshot(s)) => {
                            for u in updates_of(&s) {
                                if tx.send(u).is_err() {
                                    return;
                                }
                            }
                        }
                        Ok(Message::End { summary }) => {
                            let _ = tx
                                .send(Update::Ended(format!("the recording finished: {summary}")));
                            return;
                        }
                        Err(e) => {
                            let _ = tx.send(Update::Ended(format!("stream: {e}")));
                            return;
                        }
                    }
                }
                let _ = tx.send(Update::Ended("the recording closed the stream".into()));
            })
            .map_err(|error| StreamError::Socket {
                path: socket.to_path_buf(),
                error,
            })?;
        Ok((Attached { rx }, view))
    }

    /// Every update waiting.
    pub fn drain(&self, out: &mut Vec<Update>) {
        out.extend(self.rx.try_iter());
    }
}

/// A snapshot as the screen takes it: its currents (measured and, in a replay, simulated),
/// the run's state, and the stream's energies.
pub fn updates_of(s: &Snapshot) -> [Update; 3] {
    [
        Update::Chunk(Chunk {
            ticks: vec![s.tick],
            t_s: vec![s.t_s],
            measured_a: s.wheels.iter().map(|w| w.current_a).collect(),
            simulated_a: s
                .wheels
                .iter()
                .map(|w| w.simulated_a.unwrap_or(f64::NAN))
                .collect(),
            measured_t_s: Vec::new(),
        }),
        Update::Status(Status {
            tick: s.tick,
            t_s: s.t_s,
            timing: Timing {
                ticks: s.tick + 1,
                p99_us: s.lateness_p99_us,
                missed: s.missed_ticks,
                ..Timing::default()
            },
            dropped: s.dropped,
            links: s
                .links
                .iter()
                .map(|l| Link {
                    name: l.name.clone(),
                    health: l.health,
                    clock: l.clock,
                })
                .collect(),
            file: (!s.file.is_empty()).then(|| s.file.clone().into()),
            motors: Motors::Unknown,
            chunks_dropped: 0,
        }),
        Update::Totals(
            s.wheels
                .iter()
                .map(|w| Totals {
                    energy_j: w.energy_j,
                    paired_j: w.paired_energy_j.map(|p| (p.measured_j, p.simulated_j)),
                })
                .collect(),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_daq::recorder::schema::LinkHealth;
    use rig_daq::stream::LinkSnapshot;

    #[test]
    fn a_snapshots_links_reach_the_status() {
        let s = Snapshot {
            tick: 40,
            links: vec![LinkSnapshot {
                name: "m1".into(),
                health: LinkHealth {
                    frames: 41,
                    crc_errors: 2,
                    ..LinkHealth::default()
                },
                clock: None,
            }],
            ..Snapshot::default()
        };
        let [_, Update::Status(st), _] = updates_of(&s) else {
            panic!("a chunk, then a status, then the totals");
        };
        assert_eq!(st.links.len(), 1);
        assert_eq!(st.links[0].name, "m1");
        assert_eq!(
            (st.links[0].health.frames, st.links[0].health.crc_errors),
            (41, 2)
        );
    }

    #[test]
    fn a_replays_simulated_current_and_the_streams_energies_reach_the_table() {
        use rig_daq::stream::{PairedEnergy, WheelSnapshot};
        let s = Snapshot {
            tick: 200,
            t_s: 1.0,
            supply_v: Some(12.0),
            wheels: vec![WheelSnapshot {
                n: 1,
                current_a: 0.6,
                simulated_a: Some(0.5),
                energy_j: Some(3.0),
                paired_energy_j: Some(PairedEnergy {
                    measured_j: 2.4,
                    simulated_j: 2.0,
                }),
                ..WheelSnapshot::default()
            }],
            ..Snapshot::default()
        };
        let mut view = View::new("recording", 0.1, 12.0, &[(1, None)]);
        view.totals_from_stream = true;
        for u in updates_of(&s) {
            view.apply(u);
        }
        let w = &view.wheels[0];
        assert_eq!(w.simulated.back(), Some(&(1.0, 0.5)));
        // The stream's energy, not 12 V × 0.6 A × 0.1 s from the one snapshot.
        assert_eq!(w.stats.energy_j, 3.0);
        // (2.4 − 2.0) / 2.0.
        assert!((w.stats.mean_error_pct().unwrap() - 20.0).abs() < 1e-9);
    }
}
