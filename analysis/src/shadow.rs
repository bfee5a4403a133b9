//! Shadow flights (`cbl fly --source ros2:… --shadow`): another navigator flew the vehicle, this
//! pilot only decided. The file holds this pilot's decisions on `/cbl/command` and what really
//! flew on `/cbl/flown_command`; [`flown_run`] turns the latter into a run of its own, frame for
//! frame, so [`crate::compare()`] shows where the shadow would have disagreed with what flew.

use crate::read::{Command, Flight};
use crate::{Error, Result};

/// What flew, as a run beside the shadow's own.
#[derive(Debug, Clone)]
pub struct FlownRun {
    /// The flight with each processed frame's command replaced by the flown one, and no
    /// estimates or timings (the navigator that flew recorded none here).
    pub flight: Flight,
    /// Processed frames given a flown command.
    pub paired: u64,
    /// Processed frames before any flown command arrived (no flown command for them).
    pub before_first: u64,
    /// Processed frames whose flown command is no action of Algorithm 1 (a backward pitch, a
    /// climb): left undecided in the flown run, so they count in neither agreement nor
    /// disagreement.
    pub unmatched: u64,
}

/// The run that really flew in shadow flight `shadow`.
///
/// Each processed frame is paired with the navigator's answer to it: the first flown command
/// that arrived after the frame did, not already paired with an earlier frame, if it came
/// before the frame after next (frames can arrive bunched, closer than the navigator's
/// latency). Otherwise — a navigator slower than two frames, or one that skipped the frame —
/// with the command in force when the next frame arrived: the last one that arrived before
/// it (at the end of the flight, the last one). Its action is
/// [`flightlog::messages::FlownCommand::action`]: LAND for a land, a roll or yaw for a
/// correction, else FORWARD or HOVER.
pub fn flown_run(shadow: &Flight) -> Result<FlownRun> {
    if shadow.flown.is_empty() {
        return Err(Error::Input(format!(
            "{}: not a shadow flight (no /cbl/flown_command messages): compare needs two runs, \
             or a flight recorded with `cbl fly --shadow`",
            shadow.path.display()
        )));
    }
    let flown = &shadow.flown;
    let mut flight = shadow.clone();
    // Arrival of each frame, and of the first and second frames that arrived after it.
    let arrivals: Vec<Option<u64>> = flight.frames.iter().map(|f| f.arrival_ns).collect();
    let later = |i: usize, nth: usize| -> u64 {
        let after = arrivals.get(i).copied().flatten().unwrap_or(0);
        arrivals
            .iter()
            .skip(i + 1)
            .flatten()
            .copied()
            .filter(|t| *t >= after)
            .nth(nth)
            .unwrap_or(u64::MAX)
    };
    // The next flown command not yet paired.
    let mut unpaired = 0usize;
    let (mut paired, mut before_first, mut unmatched) = (0u64, 0u64, 0u64);
    for (i, frame) in flight.frames.iter_mut().enumerate() {
        frame.estimate = None;
        frame.timing = None;
        if frame.command.is_none() {
            continue;
        }
        let arrived = frame.arrival_ns.unwrap_or(0);
        let (next, after_next) = (later(i, 0), later(i, 1));
        let first_after = unpaired
            + flown
                .get(unpaired..)
                .unwrap_or_default()
                .partition_point(|f| f.arrival_ns <= arrived);
        let answer = flown.get(first_after).filter(|f| f.arrival_ns < after_next);
        let chosen = match answer {
            Some(f) => {
                unpaired = first_after + 1;
                Some(f)
            }
            None => flown
                .partition_point(|f| f.arrival_ns < next)
                .checked_sub(1)
                .and_then(|at| flown.get(at)),
        };
        let Some(chosen) = chosen else {
            before_first += 1;
            frame.command = None;
            continue;
        };
        frame.command = match chosen.action {
            Some(action) => {
                paired += 1;
                Some(Command {
                    action,
                    pitch: chosen.pitch as f32,
                    roll: chosen.roll as f32,
                    yaw: chosen.yaw as f32,
                    out_of_bounds_s: 0.0,
                    decided_ns: chosen.arrival_ns,
                })
            }
            None => {
                unmatched += 1;
                None
            }
        };
    }
    flight.flown.clear();
    Ok(FlownRun {
        flight,
        paired,
        before_first,
        unmatched,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::read::{Flown, Frame};
    use flightlog::messages::Action;

    fn frame(seq: u64, arrival_ms: u64, action: Option<Action>) -> Frame {
        Frame {
            frame_seq: seq,
            arrival_ns: Some(arrival_ms * 1_000_000),
            command: action.map(|action| Command {
                action,
                pitch: 0.0,
                roll: 0.0,
                yaw: 0.0,
                out_of_bounds_s: 0.0,
                decided_ns: arrival_ms * 1_000_000 + 3_000_000,
            }),
            ..Frame::default()
        }
    }

    fn flown(at_ms: u64, action: Option<Action>, pitch: f64) -> Flown {
        Flown {
            arrival_ns: at_ms * 1_000_000,
            land: action == Some(Action::Land),
            pitch,
            roll: 0.0,
            yaw: 0.0,
            action,
        }
    }

    fn shadow(frames: Vec<Frame>, flown: Vec<Flown>) -> Flight {
        Flight {
            path: "shadow.mcap".into(),
            metadata: Default::default(),
            frames,
            events: Vec::new(),
            flown,
            station_commands: Vec::new(),
            start_ns: 0,
            end_ns: 1_000_000_000,
            damage: Vec::new(),
            anomalies: Vec::new(),
        }
    }

    #[test]
    fn each_frame_is_paired_with_the_answer_to_it_or_what_still_flew() {
        let f = shadow(
            vec![
                frame(0, 0, Some(Action::Hover)),
                frame(1, 33, Some(Action::Forward)),
                frame(2, 36, Some(Action::RollLeft)), // bunched: 3 ms after frame 1
                frame(3, 66, None),                   // not processed by the shadow
                frame(4, 100, Some(Action::YawLeft)),
                frame(5, 133, Some(Action::Forward)),
                frame(6, 166, Some(Action::Forward)),
                frame(7, 200, Some(Action::Forward)),
            ],
            vec![
                // Answers to frames 1 and 2, both after frame 2 arrived.
                flown(38, Some(Action::Forward), 0.3),
                flown(40, Some(Action::RollLeft), 0.3),
                // Frame 4 answered late (after frame 6 arrived): frame 4 keeps what still
                // flew; frame 5 takes the answer as the first unpaired command after it
                // (which frame a command answers is not on the wire).
                flown(170, Some(Action::YawLeft), 0.0),
                // The last command is a backward pitch: no action of Algorithm 1.
                flown(205, None, -0.5),
            ],
        );
        let run = flown_run(&f).unwrap();
        let actions: Vec<Option<Action>> = run
            .flight
            .frames
            .iter()
            .map(|f| f.command.map(|c| c.action))
            .collect();
        assert_eq!(
            actions,
            [
                None, // nothing had flown before frame 1 arrived
                Some(Action::Forward),
                Some(Action::RollLeft),
                None,
                Some(Action::RollLeft),
                Some(Action::YawLeft),
                None,
                None,
            ]
        );
        assert_eq!((run.paired, run.before_first, run.unmatched), (4, 1, 2));
        assert!(run.flight.frames.iter().all(|f| f.estimate.is_none()));
        assert!(run.flight.flown.is_empty());
    }

    #[test]
    fn a_flight_without_flown_commands_is_not_a_shadow() {
        let err = flown_run(&shadow(vec![frame(0, 0, Some(Action::Hover))], vec![])).unwrap_err();
        assert!(err.to_string().contains("not a shadow flight"), "{err}");
    }
}
