//! The navigation executor under HETT's protocol (SPEC §5): the UAV flies at 50 m above the
//! ground with two kinds of primitive actions, forward 5 m and turn ±30°. A *coarse step*
//! moves toward a goal with up to `move_iteration` = 10 primitives and ends early once within
//! 5 m of it; Stage 1 repeats coarse steps until the goal is within 5 m. Every coarse step of
//! Stage 1, of a boundary replan and every Stage-2 action counts against the episode-level
//! maximum action length (20). The trajectory is logged after every primitive that moves the
//! UAV, with the index where each stage begins and the index of the pose that ends each action
//! step (HETT's agent logs one pose per action step; `hett_2d` scores the flight sampled there).

use lguvi_core::model::Pose;
use serde::Serialize;

pub const FORWARD_M: f64 = 5.0;
pub const TURN_DEG: f64 = 30.0;
pub const MOVE_ITERATION: usize = 10;
pub const GOAL_TOLERANCE_M: f64 = 5.0;
pub const MAX_ACTIONS: usize = 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Stage1,
    Replan,
    Stage2,
    Terminal,
    /// The confirmation stage's re-approach (`full+confirm`).
    Confirm,
}

/// The UAV's state and its log.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    pub pos: [f64; 3],
    pub yaw_rad: f64,
    /// First point: the start pose as given; later points at flight altitude.
    pub poses: Vec<Pose>,
    /// (stage, index of the first pose logged in it).
    pub stages: Vec<(Stage, usize)>,
    /// Index of the pose at the end of each action step (coarse steps and the terminal move).
    pub action_ends: Vec<usize>,
    pub actions_used: usize,
    pub max_actions: usize,
    pub primitives: usize,
    pub turns: usize,
}

/// How a call to fly toward a goal ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlyResult {
    pub steps: usize,
    pub reached: bool,
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a % t;
    if x > std::f64::consts::PI {
        x -= t;
    } else if x < -std::f64::consts::PI {
        x += t;
    }
    x
}

pub fn xy_dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    lguvi_core::model::xy_distance_m(a, b)
}

/// Direct displacements a flight's log makes room for beyond its coarse steps: the terminal
/// move, at most one per episode (the confirmation's re-approach flies coarse steps).
const DISPLACEMENTS: usize = 1;

/// Budgets above this many actions get the log of this many at first and grow past it.
const RESERVED_ACTIONS_CAP: usize = 64;

/// Stage marks a log makes room for: one of each [`Stage`].
const STAGE_MARKS: usize = 5;

impl Flight {
    /// A flight at `start`, its log sized for its action budget (up to 64 actions,
    /// `RESERVED_ACTIONS_CAP`): every pose a coarse step or the terminal displacement logs,
    /// every action end and every stage mark then go into room made here, so no step allocates
    /// (tests/allocations.rs). When the episode ends its poses and stage marks are copied out
    /// and this room freed; the action ends move into the run with the few spare places left.
    pub fn new(start: Pose, flight_z: f64, max_actions: usize) -> Flight {
        let actions = max_actions.min(RESERVED_ACTIONS_CAP);
        let mut poses = Vec::with_capacity(1 + actions * MOVE_ITERATION + DISPLACEMENTS);
        poses.push(start);
        Flight {
            pos: [start.xyz[0], start.xyz[1], flight_z],
            yaw_rad: start.yaw_rad,
            poses,
            stages: Vec::with_capacity(STAGE_MARKS),
            action_ends: Vec::with_capacity(actions + DISPLACEMENTS),
            actions_used: 0,
            max_actions,
            primitives: 0,
            turns: 0,
        }
    }

    pub fn xy(&self) -> [f64; 2] {
        [self.pos[0], self.pos[1]]
    }

    pub fn actions_left(&self) -> usize {
        self.max_actions.saturating_sub(self.actions_used)
    }

    /// Marks the start of a stage at the current end of the log.
    pub fn begin(&mut self, stage: Stage) {
        self.stages.push((stage, self.poses.len()));
    }

    /// Index of the first pose of `stage`, if it began.
    pub fn stage_start(&self, stage: Stage) -> Option<usize> {
        self.stages.iter().find(|s| s.0 == stage).map(|s| s.1)
    }

    fn log(&mut self) {
        self.poses.push(Pose {
            xyz: self.pos,
            yaw_rad: self.yaw_rad,
            pitch_rad: 0.0,
        });
    }

    /// One primitive toward `goal`: turn when the bearing is more than half a turn step off,
    /// otherwise forward. Returns false (and does nothing) when already within tolerance.
    fn primitive(&mut self, goal: [f64; 2]) -> bool {
        let (dx, dy) = (goal[0] - self.pos[0], goal[1] - self.pos[1]);
        if (dx * dx + dy * dy).sqrt() <= GOAL_TOLERANCE_M {
            return false;
        }
        let err = wrap(dy.atan2(dx) - self.yaw_rad);
        let step = TURN_DEG.to_radians();
        if err.abs() > step / 2.0 {
            self.yaw_rad = wrap(self.yaw_rad + step * err.signum());
            self.turns += 1;
        } else {
            self.pos[0] += FORWARD_M * self.yaw_rad.cos();
            self.pos[1] += FORWARD_M * self.yaw_rad.sin();
            self.log();
        }
        self.primitives += 1;
        true
    }

    /// One coarse step (one action of the budget): up to `move_iteration` primitives toward
    /// `goal`, ending early within tolerance. Returns false when no budget is left or the goal
    /// is already within tolerance (no action is spent then).
    pub fn coarse_step(&mut self, goal: [f64; 2]) -> bool {
        if self.actions_left() == 0 || xy_dist(self.xy(), goal) <= GOAL_TOLERANCE_M {
            return false;
        }
        self.actions_used += 1;
        for _ in 0..MOVE_ITERATION {
            if !self.primitive(goal) {
                break;
            }
        }
        self.action_ends.push(self.poses.len() - 1);
        true
    }

    /// Coarse steps toward `goal` until within `tolerance_m`, `max_steps` steps or the budget.
    pub fn fly_to(&mut self, goal: [f64; 2], tolerance_m: f64, max_steps: usize) -> FlyResult {
        let mut steps = 0;
        while steps < max_steps && xy_dist(self.xy(), goal) > tolerance_m {
            if !self.coarse_step(goal) {
                break;
            }
            steps += 1;
        }
        FlyResult {
            steps,
            reached: xy_dist(self.xy(), goal) <= tolerance_m,
        }
    }

    /// A direct displacement (the terminal refinement): logged as one more pose.
    pub fn displace(&mut self, to: [f64; 2]) {
        self.pos[0] = to[0];
        self.pos[1] = to[1];
        self.log();
        self.action_ends.push(self.poses.len() - 1);
    }

    /// Path length in xy over the logged poses from index `from`.
    pub fn path_length_from(&self, from: usize) -> f64 {
        self.poses
            .get(from.saturating_sub(1)..)
            .unwrap_or(&[])
            .windows(2)
            .map(|w| xy_dist(w[0].xy(), w[1].xy()))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start(x: f64, y: f64, yaw: f64) -> Pose {
        Pose {
            xyz: [x, y, 60.0],
            yaw_rad: yaw,
            pitch_rad: 0.0,
        }
    }

    #[test]
    fn stage1_reaches_within_tolerance() {
        let mut f = Flight::new(start(0.0, 0.0, 0.0), 50.0, MAX_ACTIONS);
        let r = f.fly_to([100.0, 40.0], GOAL_TOLERANCE_M, usize::MAX);
        assert!(r.reached);
        assert!(xy_dist(f.xy(), [100.0, 40.0]) <= 5.0);
        // ~108 m at 5 m a primitive, 10 primitives a step: at least 3 steps.
        assert!(r.steps >= 3 && r.steps <= 4, "{r:?}");
        assert_eq!(f.actions_used, r.steps);
        // One pose ends each step; the last one is the final pose.
        assert_eq!(f.action_ends.len(), r.steps);
        assert_eq!(f.action_ends.last(), Some(&(f.poses.len() - 1)));
        assert!(f.action_ends.windows(2).all(|w| w[0] < w[1]));
        assert!(f.poses[1..].iter().all(|p| p.xyz[2] == 50.0));
    }

    #[test]
    fn budget_is_enforced() {
        let mut f = Flight::new(start(0.0, 0.0, 0.0), 50.0, 2);
        let r = f.fly_to([1000.0, 0.0], GOAL_TOLERANCE_M, usize::MAX);
        assert!(!r.reached);
        assert_eq!(r.steps, 2);
        assert!((f.pos[0] - 100.0).abs() < 1e-9);
        assert!(!f.coarse_step([1000.0, 0.0]));
    }

    #[test]
    fn turning_costs_primitives_and_goal_behind_is_reached() {
        let mut f = Flight::new(start(0.0, 0.0, 0.0), 50.0, MAX_ACTIONS);
        assert!(f.coarse_step([-30.0, 0.0]));
        // 6 turns of 30° to face backwards, then 4 forward moves.
        assert_eq!(f.turns, 6);
        assert!((f.pos[0] + 20.0).abs() < 1e-9);
        let r = f.fly_to([-30.0, 0.0], GOAL_TOLERANCE_M, usize::MAX);
        assert!(r.reached);
    }

    #[test]
    fn no_action_when_already_there() {
        let mut f = Flight::new(start(0.0, 0.0, 0.0), 50.0, MAX_ACTIONS);
        assert!(!f.coarse_step([3.0, 3.0]));
        assert_eq!(f.actions_used, 0);
        f.displace([10.0, 0.0]);
        assert_eq!(f.path_length_from(0), 10.0);
    }
}
