//! The words for how a flight ended and what the autopilot navigated on: one
//! vocabulary for `driftguard-sitl serve`'s summary, `driftguard rehearse`'s table
//! and sentences, and the docs.
//!
//! The world judges the truth ([`Outcome`]: goal, obstacle, arena bounds, step
//! limit); the autopilot knows what it was doing when that happened. So a LAND
//! that touches down below the arena's floor is `landed`, not `left-arena`, and a
//! flight that no companion steered (watch mode: the autopilot holds its hover) and
//! that runs to the step limit is `hover-end`, not a mission lost to `timeout`.

use super::core::{EpisodeReport, Mode};
use crate::world::{Aiding, Outcome, Source};

/// How a flight ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Within the success radius of the goal.
    Goal,
    /// Touched the obstacle.
    Collision,
    /// Flew out of the scene's bounds: led astray.
    LeftArena,
    /// Touched down in LAND (the response chain's last step, or a LAND asked for):
    /// disarmed on the ground, or below the arena's floor.
    Landed,
    /// Nobody steered it (no setpoint came): it held its hover until the step limit.
    HoverEnd,
    /// Steered towards the goal but the step limit came first.
    Timeout,
    /// Not over yet.
    Flying,
}

impl Ending {
    /// The flight's ending from the world's outcome, the flight mode and armed state
    /// at the end, and the setpoints the companion sent. LAND is `landed` once it
    /// disarmed on touchdown, or when its descent took the vehicle below the arena's
    /// floor (a touchdown the autopilot, on a wrong height, did not see).
    #[must_use]
    pub fn of(outcome: Option<Outcome>, mode: Mode, armed: bool, setpoints: u64) -> Ending {
        let landing = mode == Mode::Land;
        match outcome {
            None => Ending::Flying,
            Some(Outcome::Goal) => Ending::Goal,
            Some(Outcome::Collision) => Ending::Collision,
            Some(Outcome::LeftArena) if landing => Ending::Landed,
            Some(Outcome::Timeout) if landing && !armed => Ending::Landed,
            Some(Outcome::LeftArena) => Ending::LeftArena,
            Some(Outcome::Timeout) if setpoints == 0 => Ending::HoverEnd,
            Some(Outcome::Timeout) => Ending::Timeout,
        }
    }

    /// Lower-case name: `goal`, `collision`, `left-arena`, `landed`, `hover-end`,
    /// `timeout`, `flying`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Ending::Goal => "goal",
            Ending::Collision => "collision",
            Ending::LeftArena => "left-arena",
            Ending::Landed => "landed",
            Ending::HoverEnd => "hover-end",
            Ending::Timeout => "timeout",
            Ending::Flying => "flying",
        }
    }

    /// The ending by name (the inverse of [`Ending::name`]).
    #[must_use]
    pub fn from_name(name: &str) -> Option<Ending> {
        [
            Ending::Goal,
            Ending::Collision,
            Ending::LeftArena,
            Ending::Landed,
            Ending::HoverEnd,
            Ending::Timeout,
            Ending::Flying,
        ]
        .into_iter()
        .find(|e| e.name() == name)
    }

    /// The ending in words, for a sentence.
    #[must_use]
    pub fn words(self) -> &'static str {
        match self {
            Ending::Goal => "reached the goal",
            Ending::Collision => "collided with the obstacle",
            Ending::LeftArena => "mission lost: led out of the scene's bounds",
            Ending::Landed => "landed",
            Ending::HoverEnd => "held its hover until the end of the flight",
            Ending::Timeout => "mission lost: out of time before the goal",
            Ending::Flying => "still flying",
        }
    }
}

/// What the autopilot's position estimate rests on: `gnss`, `extnav` (source set 2
/// on the companion's fresh ODOMETRY) or `inertial` (source set 2 dead reckoning).
#[must_use]
pub fn position_source(source: Source, aiding: Aiding) -> &'static str {
    match (source, aiding) {
        (_, Aiding::ExternalNav) => "extnav",
        (Source::Gnss, _) => "gnss",
        (Source::Inertial, _) => "inertial",
    }
}

impl EpisodeReport {
    /// How the flight ended, given the setpoints the companion sent.
    #[must_use]
    pub fn ending(&self, setpoints: u64) -> Ending {
        Ending::of(self.outcome, self.mode, self.armed, setpoints)
    }

    /// What the position estimate rests on now ([`position_source`]).
    #[must_use]
    pub fn position_source(&self) -> &'static str {
        position_source(self.source, self.aiding)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_landing_is_landed_and_an_unsteered_hover_is_not_a_lost_mission() {
        let below_floor = Ending::of(Some(Outcome::LeftArena), Mode::Land, true, 40);
        assert_eq!(below_floor, Ending::Landed);
        let disarmed = Ending::of(Some(Outcome::Timeout), Mode::Land, false, 40);
        assert_eq!(disarmed, Ending::Landed);
        let descending = Ending::of(Some(Outcome::Timeout), Mode::Land, true, 40);
        assert_eq!(descending, Ending::Timeout);
        assert_eq!(
            Ending::of(Some(Outcome::LeftArena), Mode::Guided, true, 40),
            Ending::LeftArena
        );
        assert_eq!(
            Ending::of(Some(Outcome::Timeout), Mode::Guided, true, 0),
            Ending::HoverEnd
        );
        assert_eq!(
            Ending::of(Some(Outcome::Timeout), Mode::Guided, true, 1),
            Ending::Timeout
        );
        assert_eq!(Ending::of(None, Mode::Guided, true, 0), Ending::Flying);
        assert!(!Ending::HoverEnd.words().contains("lost"));
        assert!(!Ending::Landed.words().contains("astray"));
    }

    #[test]
    fn names_round_trip_and_the_goal_keeps_the_worlds_word() {
        for e in [
            Ending::Goal,
            Ending::Collision,
            Ending::LeftArena,
            Ending::Landed,
            Ending::HoverEnd,
            Ending::Timeout,
            Ending::Flying,
        ] {
            assert_eq!(Ending::from_name(e.name()), Some(e));
        }
        for o in [Outcome::Goal, Outcome::Collision, Outcome::LeftArena] {
            assert_eq!(Ending::of(Some(o), Mode::Guided, true, 1).name(), o.name());
        }
    }

    #[test]
    fn the_source_says_extnav_whenever_the_companion_aids() {
        assert_eq!(
            position_source(Source::Inertial, Aiding::ExternalNav),
            "extnav"
        );
        assert_eq!(
            position_source(Source::Inertial, Aiding::DeadReckoning),
            "inertial"
        );
        assert_eq!(position_source(Source::Gnss, Aiding::Gnss), "gnss");
    }
}
