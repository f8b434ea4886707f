//! The controller's 10 Hz clock over the simulator's 15 Hz frames.
//!
//! The simulator integrates in frames of `1 / simulation_frequency`
//! (15 Hz, highway-env's `simulation_frequency`); in every frame the
//! MDPVehicle's speed and steering controllers track the ego's target
//! speed and lane. The controller commands at [`CONTROL_HZ`]: at each
//! control tick it looks for a newer plan and, when there is one, hands
//! its meta-action to the vehicle (`DiscreteMetaAction.act`, which moves
//! the targets); the frames up to the next tick track those targets.
//! Ticks do not divide frames evenly (1.5 frames a tick), so tick `i` of a
//! policy step falls on frame `ceil(i · 15 / 10)`: frames 0, 2, 3, 5, 6,
//! 8, 9, 11, 12, 14, alternately 2 and 1 frames apart, every 1 s step
//! exactly 10 ticks. Tick 0 is frame 0, where highway-env applies a policy
//! step's action, so a plan that is there at tick 0 gives exactly
//! `World::step`.

/// Control ticks per second.
pub const CONTROL_HZ: u16 = 10;

/// Which frames of a policy step are control ticks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TickClock {
    frames_per_step: u16,
    ticks_per_step: u16,
}

impl TickClock {
    /// The clock for `frames_per_step` frames and `policy_frequency`
    /// policy steps a second (at least one tick a step).
    #[must_use]
    pub fn new(frames_per_step: u16, policy_frequency: u16) -> Self {
        TickClock {
            frames_per_step,
            ticks_per_step: CONTROL_HZ.checked_div(policy_frequency).unwrap_or(1).max(1),
        }
    }

    /// Ticks in one policy step.
    #[must_use]
    pub fn ticks_per_step(&self) -> u16 {
        self.ticks_per_step
    }

    /// The frame tick `i` falls on: `ceil(i · frames / ticks)`.
    #[must_use]
    pub fn frame_of(&self, tick: u16) -> u16 {
        let (f, t) = (
            u32::from(self.frames_per_step),
            u32::from(self.ticks_per_step),
        );
        let frame = (u32::from(tick) * f).div_ceil(t.max(1));
        u16::try_from(frame).unwrap_or(u16::MAX)
    }

    /// The tick that falls on `frame`, if one does (the first, when more
    /// ticks than frames share it).
    #[must_use]
    pub fn tick_at(&self, frame: u16) -> Option<u16> {
        (0..self.ticks_per_step).find(|&i| self.frame_of(i) == frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_ticks_over_fifteen_frames() {
        let c = TickClock::new(15, 1);
        assert_eq!(c.ticks_per_step(), 10);
        let ticks: Vec<u16> = (0..15).filter(|&f| c.tick_at(f).is_some()).collect();
        assert_eq!(ticks, [0, 2, 3, 5, 6, 8, 9, 11, 12, 14]);
        assert_eq!(c.tick_at(0), Some(0));
        assert_eq!(c.tick_at(14), Some(9));
        assert_eq!(c.tick_at(1), None);
        // 2 Hz policy, 15 Hz frames: 7 frames a step, 5 ticks.
        let c = TickClock::new(7, 2);
        let ticks: Vec<u16> = (0..7).filter(|&f| c.tick_at(f).is_some()).collect();
        assert_eq!(ticks, [0, 2, 3, 5, 6]);
        // Degenerate configurations still tick at frame 0.
        assert_eq!(TickClock::new(15, 0).tick_at(0), Some(0));
        assert_eq!(TickClock::new(0, 1).tick_at(0), Some(0));
    }
}
