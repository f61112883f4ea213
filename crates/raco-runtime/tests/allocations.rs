//! Issue 18 asks for no allocation per step in the executor and the backbone's hot path. These
//! tests count heap allocations and reallocations with `stats_alloc`'s instrumented system
//! allocator (the workspace forbids `unsafe`, which a global allocator of our own needs) and
//! fail when a step makes one.
//!
//! What a flight allocates once (its log's capacity in [`Flight::new`], the first Stage-2 step's
//! plan and its key) is not counted. Counted: in the executor's flights, every coarse step,
//! primitive, logged pose, stage mark and the terminal displacement; in the simulated
//! backbone's, every Stage-2 step after the first and the coarse step it flies.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use lguvi_core::model::Split;
use raco_runtime::backbone::{Backbone, Stage2Action, Stage2Context};
use raco_runtime::executor::{Flight, GOAL_TOLERANCE_M, MAX_ACTIONS, Stage};
use raco_runtime::view::RuntimeEpisode;
use raco_runtime::world::{SimulatedBackbone, Stage2View};
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<std::alloc::System> = &INSTRUMENTED_SYSTEM;

/// One test, so that nothing else in this process allocates while it counts: the counter is the
/// process's, and the test harness prints (and allocates) on its own thread whenever a test ends.
/// The dataset is made first, so the harness's thread is long idle when the first check counts,
/// and rayon's workers (started by the generator) are idle while a check counts.
#[test]
fn steps_allocate_nothing() {
    let w = common::small_world();
    the_counter_sees_an_allocation();
    a_flights_steps_allocate_nothing();
    the_fullest_flights_fill_their_room_without_allocating();
    the_simulated_backbones_later_stage2_steps_allocate_nothing(&w);
}

/// Runs `f` with the process's allocations and reallocations counted; its result and the count.
fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let region = Region::new(GLOBAL);
    let out = f();
    let c = region.change();
    (out, c.allocations + c.reallocations)
}

fn the_counter_sees_an_allocation() {
    let (v, n) = counted(|| vec![1u8; std::hint::black_box(3)]);
    assert_eq!((v.len(), n), (3, 1));
    let (v, n) = counted(|| {
        let mut v = Vec::with_capacity(std::hint::black_box(1));
        v.extend([1u8, 2]);
        v
    });
    assert_eq!((v.len(), n), (2, 2));
    let (_, n) = counted(|| 1 + 1);
    assert_eq!(n, 0);
}

/// A flight of every kind of step: Stage 1 to a far goal, a replan, Stage 2 in single coarse
/// steps with turns, a terminal displacement and a confirmation re-approach, to the action
/// budget and past it.
fn a_flights_steps_allocate_nothing() {
    let start = lguvi_core::model::Pose {
        xyz: [100.0, 200.0, 120.0],
        yaw_rad: 0.3,
        pitch_rad: -0.4,
    };
    for max_actions in [1, 5, MAX_ACTIONS] {
        let mut flight = Flight::new(start, 50.0, max_actions);
        let (poses, n) = counted(|| {
            flight.begin(Stage::Stage1);
            flight.fly_to([400.0, -150.0], GOAL_TOLERANCE_M, usize::MAX);
            flight.begin(Stage::Replan);
            flight.fly_to([380.0, -100.0], GOAL_TOLERANCE_M, 2);
            flight.begin(Stage::Stage2);
            for k in 0..30 {
                let a = f64::from(k) * 0.7;
                flight.coarse_step([300.0 + 40.0 * a.cos(), -120.0 + 40.0 * a.sin()]);
            }
            flight.begin(Stage::Terminal);
            flight.displace([310.0, -118.0]);
            flight.begin(Stage::Confirm);
            flight.fly_to([250.0, 0.0], GOAL_TOLERANCE_M, usize::MAX);
            flight.poses.len()
        });
        assert_eq!(flight.actions_used, max_actions, "the budget is spent");
        assert!(
            poses > max_actions,
            "{poses} poses at {max_actions} actions"
        );
        assert_eq!(
            n, 0,
            "{n} allocations in the steps of a flight of {max_actions} actions ({poses} poses)"
        );
    }
}

/// The most a budget logs: every action ten moves straight ahead, then the terminal
/// displacement. At 21 actions (`action-len-21`'s budget) and at the reservation's cap of 64, the
/// log is then exactly full, and nothing was allocated.
fn the_fullest_flights_fill_their_room_without_allocating() {
    let yaw: f64 = 0.3;
    let start = lguvi_core::model::Pose {
        xyz: [0.0, 0.0, 120.0],
        yaw_rad: yaw,
        pitch_rad: 0.0,
    };
    for max_actions in [MAX_ACTIONS + 1, 64] {
        let far = 100.0 * max_actions as f64;
        let mut flight = Flight::new(start, 50.0, max_actions);
        let room = flight.poses.capacity();
        let ((), n) = counted(|| {
            flight.begin(Stage::Stage1);
            flight.fly_to(
                [far * yaw.cos(), far * yaw.sin()],
                GOAL_TOLERANCE_M,
                usize::MAX,
            );
            flight.begin(Stage::Terminal);
            flight.displace([0.0, 0.0]);
        });
        assert_eq!(flight.actions_used, max_actions);
        assert_eq!(flight.poses.len(), 1 + 10 * max_actions + 1);
        assert_eq!(flight.poses.len(), room, "the room is the fullest log's");
        assert_eq!(n, 0, "{n} allocations at {max_actions} actions");
    }
}

/// Every Stage-2 step after the first, on the simulated backbone with either view, reads the
/// plan the first step made without allocating, and so does the coarse step it flies.
fn the_simulated_backbones_later_stage2_steps_allocate_nothing(w: &common::SmallWorld) {
    let (ds, views, world) = (&w.ds, &w.views, &w.files);
    for view in [Stage2View::Camera, Stage2View::Disc] {
        let sim = SimulatedBackbone::new(ds, world.clone(), 3).with_view(view);
        let (mut flown, mut later_steps) = (0, 0);
        for e in &ds.splits[&Split::ValUnseen].episodes {
            let ep = RuntimeEpisode::from_episode(e);
            let v = &views[&e.id.map_name];
            let (_, g) = sim.coarse(&ep, v).unwrap();
            let mut flight = Flight::new(*e.start_pose(), v.flight_z, MAX_ACTIONS);
            flight.fly_to(g, GOAL_TOLERANCE_M, 10);
            flight.begin(Stage::Stage2);
            let (handoff, handoff_yaw) = (flight.xy(), flight.yaw_rad);
            let coarse_goal = [g[0], g[1], v.flight_z];
            let act = |flight: &Flight, step: usize| {
                let c = Stage2Context {
                    flight,
                    handoff,
                    handoff_yaw,
                    coarse_goal,
                    step,
                };
                sim.stage2_action(&ep, v, &c).unwrap()
            };
            // The first step plans (and may allocate its key and memo entry).
            let mut a = act(&flight, 0);
            let mut step = 1;
            let ((), n) = counted(|| {
                while let Stage2Action::MoveTo(p) = a {
                    if flight.actions_left() == 0 || !flight.coarse_step(p) {
                        break;
                    }
                    a = act(&flight, step);
                    step += 1;
                }
            });
            assert_eq!(
                n,
                0,
                "{view:?}, {}: {n} allocations in {} Stage-2 steps after the first",
                e.id,
                step - 1
            );
            flown += 1;
            later_steps += step - 1;
        }
        assert!(
            flown > 10 && later_steps > flown,
            "{view:?}: {flown} episodes, {later_steps} later steps"
        );
    }
}
