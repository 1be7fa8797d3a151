//! Stage 2 of a tick: the references the tasks track, from the command and the seed's phase.
//!
//! Loco-manipulation uses the seed's machinery so that the QP controllers and the policies see
//! identical commands: `eps_ref = max(eps_0 - v t, 0)` comes with the command and
//! `D(eps_ref; mu = 2 l_a, l = 2 l_a)` weights the EE task by `1 - D` and the arm stow task by
//! `D`. When a target arrives that the arm cannot reach from where the robot stands, the
//! planner picks a stance from which it can, and the trunk reference moves there as `eps_ref`
//! falls: first the turn, then the drive, arriving when `D = 1/2`.
//!
//! Reach: a target is manipulated from where the robot stands when it is within `reach_m` and
//! both its bearing and the heading its orientation asks for are within `reach_yaw_rad` of the
//! trunk's heading. The heading a target asks for is the yaw that makes its orientation the
//! stand pose's EE orientation in the trunk (a gripper pointing backward asks the trunk to face
//! backward).
//!
//! Stance choice: the robot drives only along its heading (wheels roll; they do not steer),
//! so the stance lies on the line to the target. Either it faces the target and stops
//! `stance_distance_m` short of it (or turns in place to face it when it is closer than that),
//! or it backs up past the target by `stance_distance_m`, so that the target ends up in front
//! of the trunk either way. The option whose final heading is nearer the heading the target's
//! orientation asks for wins. A target straight behind that points forward is therefore reached
//! by reversing without turning, and one that points backward by turning to face it.
//!
//! Turning: the wheels cannot steer, so yaw comes from skid steering ([`crate::skid`]): while
//! the plan still has to turn, the contacts are modelled as sliding, with Coulomb friction
//! against the measured slip, and the wheels spin against each other; rolling returns for the
//! drive.

use nalgebra::{Matrix3, Vector2, Vector3, Vector6};
use wqm_models::{spatial::log3, EeCommand, PhaseVariable, SE3};

use crate::settings::{DriveSettings, EeSettings, StanceHeading, TrunkReference};

/// Yaw angle of a rotation (about world z).
pub fn yaw_of(r: &Matrix3<f64>) -> f64 {
    r[(1, 0)].atan2(r[(0, 0)])
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = a % std::f64::consts::TAU;
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    } else if x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

/// A plan turns only when the stance heading differs by more than this, rad.
const TURN_MIN_RAD: f64 = 0.05;
/// Share of the drive progress spent turning before the trunk moves.
const TURN_SHARE: f64 = 0.3;

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// One loco-mani plan: from the pose at the time the target arrived to the stance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Base xy when the plan started, m.
    pub start_xy: Vector2<f64>,
    /// Base yaw when the plan started, rad.
    pub start_yaw: f64,
    /// Stance xy, m.
    pub stance_xy: Vector2<f64>,
    /// Stance yaw (unwrapped relative to the start), rad.
    pub stance_yaw: f64,
    /// `eps_ref` when the plan started.
    pub eps_0: f64,
    /// Whether driving is needed at all.
    pub drives: bool,
}

/// The references of one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct References {
    /// `eps_ref` of the command.
    pub eps_ref: f64,
    /// The seed's phase `D(eps_ref)`.
    pub phase_d: f64,
    /// EE target.
    pub ee_target: SE3,
    /// Feed-forward EE twist of the reference (world-aligned), from successive targets.
    pub ee_velocity: Vector6<f64>,
    /// Feed-forward EE acceleration of the reference.
    pub ee_acceleration: Vector6<f64>,
    /// Trunk reference position, m.
    pub trunk_xy: Vector2<f64>,
    /// Trunk reference velocity, m/s.
    pub trunk_velocity_xy: Vector2<f64>,
    /// Trunk reference yaw, rad (unwrapped near the current yaw).
    pub trunk_yaw: f64,
    /// Trunk reference yaw rate, rad/s.
    pub trunk_yaw_rate: f64,
    /// Ground height under the wheels, m (mean of the contact points in contact).
    pub ground_z: f64,
}

/// Turns commands into references; holds the plan and the feed-forward filter state.
#[derive(Clone, Debug)]
pub struct Planner {
    drive: DriveSettings,
    ee: EeSettings,
    phase: PhaseVariable,
    plan: Option<Plan>,
    last_t_s: Option<f64>,
    last_target: Option<SE3>,
    ee_velocity: Vector6<f64>,
    ee_acceleration: Vector6<f64>,
    trunk_xy: Vector2<f64>,
    /// Velocity of the rate-limited trunk position reference, m/s.
    trunk_velocity: Vector2<f64>,
    trunk_yaw: f64,
    ground_z: f64,
    ee_nominal: Matrix3<f64>,
    /// The scheduled drive waits while the wheels slide ([`Planner::with_turn_wait`]).
    drive_waits: bool,
    /// The wheels slid on the last tick ([`Planner::set_sliding`]).
    sliding: bool,
}

impl Planner {
    /// A planner with the given settings and phase variable.
    pub fn new(drive: DriveSettings, ee: EeSettings, phase: PhaseVariable) -> Self {
        Self {
            drive,
            ee,
            phase,
            plan: None,
            last_t_s: None,
            last_target: None,
            ee_velocity: Vector6::zeros(),
            ee_acceleration: Vector6::zeros(),
            trunk_xy: Vector2::zeros(),
            trunk_velocity: Vector2::zeros(),
            trunk_yaw: 0.0,
            ground_z: 0.0,
            ee_nominal: Matrix3::identity(),
            drive_waits: false,
            sliding: false,
        }
    }

    /// Lets the scheduled drive wait for its turn (`skid.drive_waits`): while the wheels slide
    /// ([`Planner::set_sliding`]), the trunk position reference holds still instead of running
    /// on along the schedule; after the turn it moves on toward the schedule's point at up to
    /// `drive.max_speed_mps`, speeding up by at most `drive.max_acceleration_mps2`. A turn
    /// that lags its schedule then no longer leaves the reference up to a metre ahead, for the
    /// trunk to sprint after once its heading comes round. The turn's yaw reference is not
    /// held.
    pub fn with_turn_wait(mut self) -> Self {
        self.drive_waits = true;
        self
    }

    /// Whether the wheels slid on the last tick (skid steering), for [`Planner::with_turn_wait`].
    pub fn set_sliding(&mut self, sliding: bool) {
        self.sliding = sliding;
    }

    /// Sets the EE orientation in the trunk frame at the stand pose (default identity): a
    /// target asks for the trunk heading that makes its orientation this one in the trunk.
    pub fn with_nominal_ee_rotation(mut self, base_from_ee: Matrix3<f64>) -> Self {
        self.ee_nominal = base_from_ee;
        self
    }

    /// The trunk yaw a target orientation asks for: that of `R_target R_nominal^T`.
    pub fn heading_for(&self, world_from_target: &Matrix3<f64>) -> f64 {
        yaw_of(&(world_from_target * self.ee_nominal.transpose()))
    }

    /// Forgets the plan and the filters.
    pub fn reset(&mut self) {
        self.plan = None;
        self.last_t_s = None;
        self.last_target = None;
        self.ee_velocity = Vector6::zeros();
        self.ee_acceleration = Vector6::zeros();
    }

    /// The current plan, if a target has arrived.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// Whether the arm can manipulate `target` from the base at `base_xy` with heading
    /// `base_yaw` without driving or turning (see the module documentation).
    pub fn reachable_from(&self, base_xy: &Vector2<f64>, base_yaw: f64, target: &SE3) -> bool {
        let to_target = target.translation.xy() - base_xy;
        let dist = to_target.norm();
        if dist > self.drive.reach_m {
            return false;
        }
        let limit = self.drive.reach_yaw_rad;
        // Bearing: undefined right at the base origin (anything there is above the trunk).
        let bearing_ok = dist < 1e-6 || wrap_angle(to_target.y.atan2(to_target.x) - base_yaw).abs() <= limit;
        bearing_ok && wrap_angle(self.heading_for(&target.rotation) - base_yaw).abs() <= limit
    }

    /// References for time `t_s`, base placement `world_from_base`, the command, and the
    /// ground height under the wheels (`None` when no wheel is in contact).
    pub fn update(&mut self, t_s: f64, world_from_base: &SE3, command: &EeCommand, ground_z: Option<f64>) -> References {
        let base_xy = world_from_base.translation.xy();
        let base_yaw = yaw_of(&world_from_base.rotation);
        let target = command.world_from_target;
        let dt = self.last_t_s.map_or(0.0, |t0| (t_s - t0).max(0.0));
        if let Some(z) = ground_z {
            self.ground_z = z;
        }

        // A new plan when the target jumps (or on the first call).
        let jumped = self
            .last_target
            .is_none_or(|last| (last.translation - target.translation).norm() > self.drive.replan_jump_m);
        if jumped || self.plan.is_none() {
            self.plan = Some(self.make_plan(&base_xy, base_yaw, &target, command.eps_ref));
            self.trunk_xy = base_xy;
            self.trunk_velocity = Vector2::zeros();
            self.trunk_yaw = base_yaw;
            self.ee_velocity = Vector6::zeros();
            self.ee_acceleration = Vector6::zeros();
        } else if dt > 0.0 {
            if let Some(last) = self.last_target {
                // Feed-forward of the reference trajectory, by differences of successive targets.
                let lin = (target.translation - last.translation) / dt;
                let ang = log3(&(target.rotation * last.rotation.transpose())) / dt;
                let mut vel = Vector6::zeros();
                vel.fixed_rows_mut::<3>(0).copy_from(&lin);
                vel.fixed_rows_mut::<3>(3).copy_from(&ang);
                let alpha = dt / (self.ee.feedforward_filter_s + dt);
                let new_vel = self.ee_velocity + alpha * (vel - self.ee_velocity);
                let acc = (new_vel - self.ee_velocity) / dt;
                self.ee_acceleration += alpha * (acc - self.ee_acceleration);
                self.ee_velocity = new_vel;
            }
        }
        self.last_target = Some(target);
        self.last_t_s = Some(t_s);

        let phase_d = self.phase.d(command.eps_ref);
        let (trunk_xy, trunk_velocity_xy, trunk_yaw, trunk_yaw_rate) = match self.drive.reference {
            TrunkReference::Feedback => {
                let (xy, yaw) = self.feedback(&base_xy, base_yaw, &target);
                (xy, Vector2::zeros(), yaw, 0.0)
            }
            TrunkReference::Scheduled => self.scheduled_trunk(dt, &base_xy, base_yaw, command.eps_ref),
        };
        References {
            eps_ref: command.eps_ref,
            phase_d,
            ee_target: target,
            ee_velocity: self.ee_velocity,
            ee_acceleration: self.ee_acceleration,
            trunk_xy,
            trunk_velocity_xy,
            trunk_yaw,
            trunk_yaw_rate,
            ground_z: self.ground_z,
        }
    }

    /// The trunk reference of [`TrunkReference::Scheduled`] after `dt`: position, velocity, yaw
    /// (unwrapped next to the current yaw) and yaw rate.
    fn scheduled_trunk(&mut self, dt: f64, base_xy: &Vector2<f64>, base_yaw: f64, eps_ref: f64) -> (Vector2<f64>, Vector2<f64>, f64, f64) {
        let (goal_xy, goal_yaw) = self.scheduled(eps_ref);
        // Rate-limit the reference so that it never asks for more than the set speeds.
        let prev_xy = self.trunk_xy;
        let prev_yaw = self.trunk_yaw;
        let step = goal_xy - self.trunk_xy;
        let max_step = self.drive.max_speed_mps * dt;
        let accel = self.drive.max_acceleration_mps2;
        if self.drive_waits && self.sliding {
            self.trunk_velocity = Vector2::zeros();
        } else if accel.is_infinite() {
            self.trunk_xy += if step.norm() > max_step && step.norm() > 0.0 { step * (max_step / step.norm()) } else { step };
        } else if dt > 0.0 {
            // Speed toward the goal at most the set speed and what still stops at the goal
            // (`sqrt(2 a d)`), reached by a velocity change of at most `a dt`.
            let d = step.norm();
            let wanted = if d > 1e-12 { step * (self.drive.max_speed_mps.min((2.0 * accel * d).sqrt()).min(d / dt) / d) } else { Vector2::zeros() };
            let change = wanted - self.trunk_velocity;
            let max_change = accel * dt;
            self.trunk_velocity += if change.norm() > max_change { change * (max_change / change.norm()) } else { change };
            let moved = self.trunk_velocity * dt;
            if moved.norm() >= d {
                self.trunk_xy = goal_xy;
                self.trunk_velocity = Vector2::zeros();
            } else {
                self.trunk_xy += moved;
            }
        }
        let dyaw = goal_yaw - self.trunk_yaw;
        let max_dyaw = self.drive.max_yaw_rate_rad_s * dt;
        self.trunk_yaw += dyaw.clamp(-max_dyaw, max_dyaw);
        let (mut trunk_velocity_xy, trunk_yaw_rate) =
            if dt > 0.0 { ((self.trunk_xy - prev_xy) / dt, (self.trunk_yaw - prev_yaw) / dt) } else { (Vector2::zeros(), 0.0) };
        // While driving, the wheels can only move the trunk along its heading: ask for the
        // reference's component along the actual heading and nothing across it. A turn that
        // fell short (skid steering under-delivers) then ends the drive on the heading line
        // nearest the planned stance instead of fighting the rolling constraint sideways.
        let mut trunk_xy = self.trunk_xy;
        if self.plan.is_some_and(|p| p.drives) {
            let heading = Vector2::new(base_yaw.cos(), base_yaw.sin());
            trunk_xy = base_xy + heading * heading.dot(&(self.trunk_xy - base_xy));
            trunk_velocity_xy = heading * heading.dot(&trunk_velocity_xy);
        }
        // Unwrapped next to the current yaw, so that the PD error is the short way round.
        (trunk_xy, trunk_velocity_xy, base_yaw + wrap_angle(self.trunk_yaw - base_yaw), trunk_yaw_rate)
    }

    fn make_plan(&self, base_xy: &Vector2<f64>, base_yaw: f64, target: &SE3, eps_0: f64) -> Plan {
        let hold = Plan { start_xy: *base_xy, start_yaw: base_yaw, stance_xy: *base_xy, stance_yaw: base_yaw, eps_0, drives: false };
        if self.reachable_from(base_xy, base_yaw, target) {
            return hold;
        }
        let to_target = target.translation.xy() - base_xy;
        let dist = to_target.norm();
        let asked = self.heading_for(&target.rotation);
        if dist < 1e-6 {
            // Above the trunk: turn in place to the heading the orientation asks for.
            return Plan { stance_yaw: base_yaw + wrap_angle(asked - base_yaw), drives: true, ..hold };
        }
        let u = to_target / dist;
        let facing = u.y.atan2(u.x);
        let turn_facing = wrap_angle(facing - base_yaw);
        let turn_backing = wrap_angle(facing + std::f64::consts::PI - base_yaw);
        let d = self.drive.stance_distance_m;
        // The final heading nearer the one the target's orientation asks for (ties: facing).
        let faces = match self.drive.stance_heading {
            StanceHeading::Target => wrap_angle(facing - asked).abs() <= wrap_angle(facing + std::f64::consts::PI - asked).abs() + 1e-9,
            StanceHeading::ShorterTurn => turn_facing.abs() <= turn_backing.abs(),
        };
        let (stance_xy, turn) = if faces {
            // Closer than the stance distance: turn in place to face it.
            (if dist <= d { *base_xy } else { target.translation.xy() - u * d }, turn_facing)
        } else {
            (target.translation.xy() + u * d, turn_backing)
        };
        Plan { start_xy: *base_xy, start_yaw: base_yaw, stance_xy, stance_yaw: base_yaw + turn, eps_0, drives: true }
    }

    /// The trunk reference of [`TrunkReference::Feedback`]: from the current base pose and the
    /// target only. Within reach, the trunk itself; beyond, the stance of a plan made now,
    /// projected on the heading (the wheels cannot move the trunk sideways) and clipped to
    /// `max_error_m`, faded out while the turn toward the stance exceeds `max_yaw_error_rad`.
    fn feedback(&self, base_xy: &Vector2<f64>, base_yaw: f64, target: &SE3) -> (Vector2<f64>, f64) {
        let plan = self.make_plan(base_xy, base_yaw, target, 0.0);
        if !plan.drives {
            return (*base_xy, base_yaw);
        }
        let turn = wrap_angle(plan.stance_yaw - base_yaw);
        let heading = Vector2::new(base_yaw.cos(), base_yaw.sin());
        let limit = self.drive.max_error_m;
        let along = heading.dot(&(plan.stance_xy - base_xy)).clamp(-limit, limit);
        let fade = (1.0 - turn.abs() / self.drive.max_yaw_error_rad.max(1e-9)).clamp(0.0, 1.0);
        (base_xy + heading * (along * fade), base_yaw + turn)
    }

    /// The scheduled (not yet rate-limited) trunk pose for `eps_ref`.
    fn scheduled(&self, eps_ref: f64) -> (Vector2<f64>, f64) {
        let Some(p) = self.plan else { return (self.trunk_xy, self.trunk_yaw) };
        if !p.drives {
            return (p.stance_xy, p.stance_yaw);
        }
        // Progress 0 -> 1 as eps_ref falls from eps_0 to mu (where D = 1/2).
        let span = p.eps_0 - self.phase.mu;
        let s = if span > 1e-9 { ((p.eps_0 - eps_ref) / span).clamp(0.0, 1.0) } else { 1.0 };
        let turn = p.stance_yaw - p.start_yaw;
        let turn_share = if turn.abs() > TURN_MIN_RAD { TURN_SHARE } else { 0.0 };
        let yaw = p.start_yaw + turn * if turn_share > 0.0 { smoothstep(s / turn_share) } else { 1.0 };
        let drive = smoothstep((s - turn_share) / (1.0 - turn_share));
        (p.start_xy + (p.stance_xy - p.start_xy) * drive, yaw)
    }

    /// Clips a vector to a norm (used for PD errors).
    pub fn clip(v: Vector3<f64>, max_norm: f64) -> Vector3<f64> {
        let n = v.norm();
        if n > max_norm && n > 0.0 {
            v * (max_norm / n)
        } else {
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner() -> Planner {
        Planner::new(DriveSettings::default(), EeSettings::default(), PhaseVariable::from_arm_span(0.65))
    }

    fn command(x: f64, y: f64, eps_ref: f64) -> EeCommand {
        EeCommand { world_from_target: SE3::new(Matrix3::identity(), Vector3::new(x, y, 0.8)), eps_ref }
    }

    #[test]
    fn a_reachable_target_keeps_the_robot_where_it_stands() {
        let mut p = planner();
        let r = p.update(0.0, &SE3::identity(), &command(0.7, 0.1, 1.0), Some(0.0));
        assert!(!p.plan().unwrap().drives);
        assert_eq!(r.trunk_xy, Vector2::zeros());
    }

    fn rotated(x: f64, y: f64, yaw: f64, eps_ref: f64) -> EeCommand {
        EeCommand { world_from_target: SE3::new(wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, yaw)), Vector3::new(x, y, 0.8)), eps_ref }
    }

    #[test]
    fn a_near_target_behind_or_asking_for_another_heading_is_reached_by_turning_in_place() {
        // 0.6 m away (within reach_m and the stance distance) at a bearing of 170 degrees,
        // pointing away from the robot: the trunk turns in place to face it.
        let bearing = 170f64.to_radians();
        let mut p = planner();
        p.update(0.0, &SE3::identity(), &rotated(0.6 * bearing.cos(), 0.6 * bearing.sin(), bearing, 3.0), Some(0.0));
        let plan = *p.plan().unwrap();
        assert!(plan.drives && plan.stance_xy == Vector2::zeros(), "{plan:?}");
        assert!((plan.stance_yaw - bearing).abs() < 1e-9, "{plan:?}");
        // In front, but its orientation asks for a heading 2 rad away: not reachable as it is.
        let mut p = planner();
        assert!(!p.reachable_from(&Vector2::zeros(), 0.0, &rotated(0.7, 0.0, 2.0, 1.0).world_from_target));
        assert!(p.reachable_from(&Vector2::zeros(), 0.0, &rotated(0.7, 0.0, 1.0, 1.0).world_from_target));
        p.update(0.0, &SE3::identity(), &rotated(0.7, 0.0, 2.0, 1.0), Some(0.0));
        assert!(p.plan().unwrap().drives);
        // The stand pose's EE orientation in the trunk defines the heading a target asks for.
        let nominal = wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, 0.5));
        let p = planner().with_nominal_ee_rotation(nominal);
        assert!((p.heading_for(&wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, 1.5))) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_far_target_behind_pointing_backward_is_faced_not_reversed_into() {
        let mut p = planner();
        p.update(0.0, &SE3::identity(), &rotated(-3.0, 0.0, std::f64::consts::PI, 6.0), Some(0.0));
        let plan = *p.plan().unwrap();
        assert!(plan.drives);
        assert!((wrap_angle(plan.stance_yaw) - std::f64::consts::PI).abs() < 1e-9, "{plan:?}");
        assert!((plan.stance_xy - Vector2::new(-2.25, 0.0)).norm() < 1e-12, "{plan:?}");
        // The shorter-turn rule reverses past it instead, whatever its orientation.
        let drive = DriveSettings { stance_heading: StanceHeading::ShorterTurn, ..DriveSettings::default() };
        let mut p = Planner::new(drive, EeSettings::default(), PhaseVariable::from_arm_span(0.65));
        p.update(0.0, &SE3::identity(), &rotated(-3.0, 0.0, std::f64::consts::PI, 6.0), Some(0.0));
        let plan = *p.plan().unwrap();
        assert!(plan.stance_yaw.abs() < 1e-12 && (plan.stance_xy - Vector2::new(-3.75, 0.0)).norm() < 1e-12, "{plan:?}");
    }

    #[test]
    fn a_target_behind_is_reached_by_reversing_past_it_without_turning() {
        let mut p = planner();
        p.update(0.0, &SE3::identity(), &command(-3.0, 0.0, 6.0), Some(0.0));
        let plan = *p.plan().unwrap();
        assert!(plan.drives);
        assert!((plan.stance_yaw - 0.0).abs() < 1e-12);
        assert!((plan.stance_xy - Vector2::new(-3.75, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_target_to_the_side_turns_a_quarter_and_faces_it_or_backs_into_it() {
        let mut p = planner();
        p.update(0.0, &SE3::identity(), &command(0.0, 3.0, 6.0), Some(0.0));
        let plan = *p.plan().unwrap();
        assert!((plan.stance_yaw.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Either way the target is stance_distance ahead of the final heading.
        let heading = Vector2::new(plan.stance_yaw.cos(), plan.stance_yaw.sin());
        let ahead = Vector2::new(0.0, 3.0) - plan.stance_xy;
        assert!((ahead - heading * 0.75).norm() < 1e-9, "{ahead:?} {heading:?}");
    }

    #[test]
    fn with_the_turn_wait_the_drive_reference_holds_still_while_the_wheels_slide_then_speeds_up_at_the_acceleration_limit() {
        // A target 3 m to the side pointing that way: a quarter turn, then 2.25 m of drive. The
        // trunk's heading stays at the start and the wheels slide (a turn that lags) until
        // t = 6 s; then the heading has come round and they roll.
        let quarter = std::f64::consts::FRAC_PI_2;
        let run = |p: &mut Planner| {
            let (dt, speed, eps_0): (f64, f64, f64) = (0.002, 0.5, 6.0);
            let mut trace = Vec::new();
            let mut t = 0.0;
            while t < 16.0 {
                let eps = (eps_0 - speed * t).max(0.0);
                let yaw = if t < 6.0 { 0.0 } else { quarter };
                let base = SE3::new(wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, yaw)), Vector3::zeros());
                p.set_sliding(t < 6.0);
                let r = p.update(t, &base, &rotated(0.0, 3.0, quarter, eps), Some(0.0));
                trace.push((t, r));
                t += dt;
            }
            trace
        };
        let plain = run(&mut planner());
        let waiting = run(&mut planner().with_turn_wait());
        let at = |trace: &[(f64, References)], t: f64| trace.iter().find(|(ti, _)| *ti >= t).unwrap().1;
        // Without the wait the reference runs on along the stance line (only its part along
        // the lagging heading, +x, is asked of the trunk: nothing here), so that once the
        // heading comes round the trunk is asked to be most of a metre ahead at once.
        assert!(at(&plain, 5.9).trunk_xy.norm() < 1e-9, "{:?}", at(&plain, 5.9).trunk_xy);
        assert!(at(&plain, 6.01).trunk_xy.y > 0.8, "{:?}", at(&plain, 6.01).trunk_xy);
        // With it the reference holds the start while the wheels slide, then speeds up at the
        // acceleration limit (1 m/s^2) to the speed limit (0.8 m/s, after 0.8 s and 0.32 m),
        // slows down to stop at the stance, and never passes it.
        assert!(at(&waiting, 5.9).trunk_xy.norm() < 1e-9, "{:?}", at(&waiting, 5.9).trunk_xy);
        let r = at(&waiting, 7.0);
        assert!((r.trunk_xy.y - (0.32 + 0.8 * 0.2)).abs() < 0.01 && r.trunk_xy.x.abs() < 1e-9, "{:?}", r.trunk_xy);
        assert!((r.trunk_velocity_xy - Vector2::new(0.0, 0.8)).norm() < 1e-6, "{:?}", r.trunk_velocity_xy);
        assert!((at(&waiting, 15.9).trunk_xy - Vector2::new(0.0, 2.25)).norm() < 1e-9);
        let dt = 0.002;
        for w in waiting.windows(3) {
            let (v0, v1) = ((w[1].1.trunk_xy - w[0].1.trunk_xy) / dt, (w[2].1.trunk_xy - w[1].1.trunk_xy) / dt);
            // (The tick that arrives takes what is left, a few cm/s below the last speed.)
            let arrives = (w[2].1.trunk_xy - Vector2::new(0.0, 2.25)).norm() < 1e-12;
            assert!(v1.norm() <= 0.8 + 1e-9 && (arrives && v0.norm() < 0.05 || (v1 - v0).norm() <= 1.0 * dt + 1e-9), "at {}: {v0:?} -> {v1:?}", w[2].0);
            assert!(w[2].1.trunk_xy.y <= 2.25 + 1e-12);
        }
        // The yaw reference is not held: both turn alike.
        for t in [1.0, 3.0, 5.0] {
            assert_eq!(at(&plain, t).trunk_yaw, at(&waiting, t).trunk_yaw, "t = {t}");
        }
    }

    #[test]
    fn the_trunk_reference_arrives_when_the_phase_is_one_half_and_never_exceeds_the_speed_limit() {
        let mut p = planner();
        let speed: f64 = 0.5;
        let eps_0: f64 = 6.0;
        let dt = 0.002;
        let mut last = Vector2::zeros();
        let mut t = 0.0;
        let mut arrived_eps = None;
        while t < 30.0 {
            let eps = (eps_0 - speed * t).max(0.0);
            let r = p.update(t, &SE3::identity(), &command(-3.0, 0.0, eps), Some(0.0));
            assert!((r.trunk_xy - last).norm() <= 0.8 * dt + 1e-12);
            last = r.trunk_xy;
            if arrived_eps.is_none() && (r.trunk_xy - Vector2::new(-3.75, 0.0)).norm() < 1e-6 {
                arrived_eps = Some(eps);
            }
            t += dt;
        }
        let e = arrived_eps.expect("the reference reached the stance");
        assert!((e - 1.3).abs() < 0.05, "arrived at eps_ref {e}");
    }

    #[test]
    fn a_moving_target_is_fed_forward_with_its_velocity() {
        let mut p = planner();
        let dt = 0.002;
        let mut r = None;
        for k in 0..500 {
            let t = k as f64 * dt;
            r = Some(p.update(t, &SE3::identity(), &command(0.6 + 0.1 * t, 0.0, 0.0), Some(0.0)));
        }
        let v = r.unwrap().ee_velocity;
        assert!((v[0] - 0.1).abs() < 1e-6 && v.rows(1, 5).norm() < 1e-9, "{v:?}");
    }

    #[test]
    fn while_driving_the_reference_never_asks_the_trunk_to_move_sideways() {
        let mut p = planner();
        // Plan a drive straight behind, then measure the base turned by 0.3 rad.
        p.update(0.0, &SE3::identity(), &command(-3.0, 0.0, 6.0), Some(0.0));
        let turned = SE3::new(wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, 0.3)), Vector3::zeros());
        let mut r = None;
        for k in 1..2000 {
            let t = k as f64 * 0.002;
            r = Some(p.update(t, &turned, &command(-3.0, 0.0, (6.0 - 0.5 * t).max(0.0)), Some(0.0)));
        }
        let r = r.unwrap();
        let lateral = Vector2::new(-(0.3f64).sin(), (0.3f64).cos());
        assert!(r.trunk_xy.dot(&lateral).abs() < 1e-12 && r.trunk_velocity_xy.dot(&lateral).abs() < 1e-12);
        assert!(r.trunk_xy.norm() > 0.1, "the reference moves along the heading: {:?}", r.trunk_xy);
    }

    #[test]
    fn wrap_angle_returns_the_short_way_round() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI / 2.0) + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_angle(-0.1) + 0.1).abs() < 1e-15);
    }

    #[test]
    fn the_feedback_reference_depends_on_the_current_state_only() {
        let drive = DriveSettings { reference: TrunkReference::Feedback, ..DriveSettings::default() };
        let new = || Planner::new(drive.clone(), EeSettings::default(), PhaseVariable::from_arm_span(0.65));
        let at = |x: f64, y: f64, yaw: f64| SE3::new(wqm_models::spatial::exp3(&Vector3::new(0.0, 0.0, yaw)), Vector3::new(x, y, 0.5));
        // Within reach: the trunk itself, whatever the history (a planner that saw the robot
        // elsewhere first gives the same reference).
        let (mut fresh, mut seasoned) = (new(), new());
        seasoned.update(0.0, &at(-0.4, 0.2, 0.3), &command(0.7, 0.1, 1.0), Some(0.0));
        let a = fresh.update(1.0, &at(0.1, -0.05, 0.1), &command(0.7, 0.1, 1.0), Some(0.0));
        let b = seasoned.update(1.0, &at(0.1, -0.05, 0.1), &command(0.7, 0.1, 1.0), Some(0.0));
        assert_eq!(a, b);
        assert_eq!(a.trunk_xy, Vector2::new(0.1, -0.05));
        assert!((a.trunk_yaw - 0.1).abs() < 1e-12 && a.trunk_velocity_xy == Vector2::zeros() && a.trunk_yaw_rate == 0.0);
        // Far ahead: drive along the heading by the error clip, no turn.
        let r = new().update(0.0, &at(0.0, 0.0, 0.0), &command(3.0, 0.0, 6.0), Some(0.0));
        assert!((r.trunk_xy - Vector2::new(drive.max_error_m, 0.0)).norm() < 1e-12, "{:?}", r.trunk_xy);
        assert!(r.trunk_yaw.abs() < 1e-12);
        // Far to the side: turn toward it first, no drive while the turn exceeds the yaw clip.
        let r = new().update(0.0, &at(0.0, 0.0, 0.0), &command(0.0, 3.0, 6.0), Some(0.0));
        assert_eq!(r.trunk_xy, Vector2::zeros());
        assert!((r.trunk_yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{}", r.trunk_yaw);
        // Half the clip into the turn: half the drive.
        let r = new().update(0.0, &at(0.0, 0.0, 0.25), &command(3.0, 0.0, 6.0), Some(0.0));
        let heading = Vector2::new(0.25f64.cos(), 0.25f64.sin());
        assert!((r.trunk_xy - heading * (0.5 * drive.max_error_m)).norm() < 1e-12, "{:?}", r.trunk_xy);
        // Straight behind and far: reverse without turning.
        let r = new().update(0.0, &at(0.0, 0.0, 0.0), &command(-3.0, 0.0, 6.0), Some(0.0));
        assert!((r.trunk_xy - Vector2::new(-drive.max_error_m, 0.0)).norm() < 1e-12 && r.trunk_yaw.abs() < 1e-12, "{r:?}");
    }
}
