//! Skid steering: turning in place on wheels that cannot steer (see [`SkidSettings`]).
//!
//! Rolling without slip pins every contact point, so a trunk that turns about its own centre
//! would drag each wheel sideways: the QP with rolling rows can only twist the legs, which
//! stalls once they reach their range (measured near 77 degrees). While a plan still has to
//! turn, the contacts are modelled as what they physically are then, sliding: the tangential
//! force of each wheel in contact is Coulomb friction against its slip, `f_t = -mu f_z u/|u|`,
//! a linear row in `f` for the measured slip direction, so the QP's dynamics and torques match
//! the ground's. The trunk turns because each wheel spins against the others faster than a
//! rigid turn would roll it: the slip of an overspinning wheel points along its heading, so its
//! friction does too, and the left and right wheels' friction forms the yaw moment. The wheel
//! speeds are references of their own task ([`crate::TaskKind::WheelSpin`]).

use nalgebra::{Vector2, Vector3};
use wqm_models::Robot;

use crate::kinematics::TickData;
use crate::plan::{wrap_angle, yaw_of, Plan, References};
use crate::settings::SkidSettings;

/// Smallest lever of a wheel's heading about the wheels' centroid used for its speed, m.
const MIN_LEVER_M: f64 = 0.05;

/// The skid-steering state of one tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Skid {
    /// The contacts slide this tick (a turn in progress).
    pub sliding: bool,
    /// Yaw-rate reference of the turn, rad/s (0 while rolling).
    pub yaw_rate_ref: f64,
    /// Per wheel: slides this tick (sliding and in contact).
    pub slides: Vec<bool>,
    /// Per wheel: tangential force per unit normal force (world x, y) while it slides.
    pub friction_per_normal: Vec<Vector2<f64>>,
    /// Per wheel: wheel speed reference, rad/s (0 while rolling).
    pub wheel_speed_ref: Vec<f64>,
}

impl Skid {
    /// Rolling contacts for `n` wheels.
    pub fn new(n: usize) -> Self {
        Self {
            sliding: false,
            yaw_rate_ref: 0.0,
            slides: vec![false; n],
            friction_per_normal: vec![Vector2::zeros(); n],
            wheel_speed_ref: vec![0.0; n],
        }
    }

    /// Back to rolling.
    pub fn reset(&mut self) {
        self.sliding = false;
        self.yaw_rate_ref = 0.0;
        self.slides.fill(false);
        self.friction_per_normal.fill(Vector2::zeros());
        self.wheel_speed_ref.fill(0.0);
    }

    /// The state for this tick: slides while `plan` has more than the entry threshold left to
    /// turn (until it is below the exit threshold). Allocation-free.
    pub fn update(&mut self, robot: &Robot, s: &SkidSettings, tick: &TickData, refs: &References, plan: Option<&Plan>) {
        let base = &tick.base;
        let yaw = yaw_of(&base.world_from_frame.rotation);
        let remaining = plan.filter(|p| p.drives).map_or(0.0, |p| wrap_angle(p.stance_yaw - yaw).abs());
        let any_contact = tick.contacts.iter().any(|c| c.active);
        let was_sliding = self.sliding;
        let velocity = base.twist.fixed_rows::<2>(0);
        let slow = velocity.norm() <= s.max_entry_speed_mps
            && (velocity - refs.trunk_velocity_xy).norm() <= s.max_entry_velocity_error_mps;
        self.sliding = s.enabled
            && any_contact
            && refs.phase_d >= s.min_phase_d
            && if was_sliding { remaining > s.exit_yaw_error_rad } else { remaining > s.enter_yaw_error_rad && slow };
        if !self.sliding {
            self.reset();
            return;
        }
        let rate = refs.trunk_yaw_rate + s.yaw_rate_gain * (refs.trunk_yaw - yaw);
        self.yaw_rate_ref = rate.clamp(-s.max_yaw_rate_rad_s, s.max_yaw_rate_rad_s);
        let radius = robot.spec.wheel_radius_m;
        // The wheels' own turn rate (the friction sees the wheels' ground velocity, not the
        // trunk's, which the legs can twist against them): the rigid rotation that fits the
        // wheel centres' velocities about their centroid.
        let (mut centre, mut mean_v, mut n) = (Vector3::zeros(), Vector3::zeros(), 0.0);
        for (c, wc) in tick.contacts.iter().zip(&tick.wheel_centers) {
            if c.active {
                centre += wc.world_from_frame.translation;
                mean_v += wc.twist.fixed_rows::<3>(0);
                n += 1.0;
            }
        }
        centre /= n;
        mean_v /= n;
        let (mut moment, mut spread) = (0.0, 0.0);
        for (c, wc) in tick.contacts.iter().zip(&tick.wheel_centers) {
            if c.active {
                let r = wc.world_from_frame.translation - centre;
                let v = wc.twist.fixed_rows::<3>(0) - mean_v;
                moment += r.x * v.y - r.y * v.x;
                spread += r.x * r.x + r.y * r.y;
            }
        }
        let rate_now = if spread > 1e-9 { moment / spread } else { base.twist[5] };
        let rate_rim = rate_now + s.reference_rate_share * (self.yaw_rate_ref - rate_now);
        let velocity_error = refs.trunk_velocity_xy - velocity;
        let z = Vector3::z();
        for (i, c) in tick.contacts.iter().enumerate() {
            self.slides[i] = c.active;
            if !c.active {
                self.friction_per_normal[i] = Vector2::zeros();
                self.wheel_speed_ref[i] = 0.0;
                continue;
            }
            let axis = c.wheel.world_from_frame.rotation * robot.model.joints()[robot.ids.wheel[i]].axis;
            // Direction the wheel centre rolls for a positive spin: `w r (axis x z)`.
            let roll = axis.cross(&z);
            let roll = Vector2::new(roll.x, roll.y);
            let roll = if roll.norm() > 1e-6 { roll.normalize() } else { Vector2::zeros() };
            // Contact point velocity per unit yaw rate in a rigid turn about the wheels' centroid,
            // and its part along the wheel's heading (signed; kept off zero for a wheel on the
            // centre line).
            let arm = c.point - centre;
            let per_rate = Vector2::new(-arm.y, arm.x);
            let along = per_rate.dot(&roll);
            let along = if along.abs() < MIN_LEVER_M { MIN_LEVER_M.copysign(along) } else { along };
            // Rim speed that leaves the wheel's friction without yaw moment at a rate between the
            // measured one and the reference (its slip, and so its friction, along the lever
            // arm), plus an overspeed in the direction of the rate error, plus the translation
            // hold: less rim speed along a drift leans the wheel's slip, and its friction,
            // against it.
            let rim = per_rate.norm_squared() / along * rate_rim
                + along.signum() * s.overspeed_gain * (self.yaw_rate_ref - rate_now)
                + s.translation_gain * velocity_error.dot(&roll);
            let w = (rim / radius).clamp(-s.max_wheel_speed_rad_s, s.max_wheel_speed_rad_s);
            self.wheel_speed_ref[i] = w;
            let turn = per_rate * rate_now;
            // The slip the turn asks for: the rigid-turn velocity less the rim's at that spin.
            let asked = turn - roll * (w * radius);
            let measured = Vector2::new(c.velocity.x, c.velocity.y);
            let share = (measured.norm() / s.min_slip_speed_mps).min(1.0);
            let unit = |v: Vector2<f64>| if v.norm() > 1e-9 { v / v.norm() } else { Vector2::zeros() };
            let dir = unit(unit(measured) * share + unit(asked) * (1.0 - share));
            self.friction_per_normal[i] = -s.sliding_friction * dir;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use wqm_models::SE3;

    fn setup() -> (Robot, TickData, References) {
        let robot = Robot::wqm().unwrap();
        let q = robot.pose_q("stand").unwrap();
        let v = nalgebra::DVector::zeros(robot.model.nv());
        let mut tick = TickData::new(&robot).unwrap();
        tick.update(&robot, &q, &v, &[true; 4]).unwrap();
        let refs = References {
            eps_ref: 3.0,
            phase_d: 1.0,
            ee_target: SE3::identity(),
            ee_velocity: Vector6::zeros(),
            ee_acceleration: Vector6::zeros(),
            trunk_xy: Vector2::zeros(),
            trunk_velocity_xy: Vector2::zeros(),
            trunk_yaw: 0.4,
            trunk_yaw_rate: 0.0,
            ground_z: 0.0,
        };
        (robot, tick, refs)
    }

    fn plan(stance_yaw: f64) -> Plan {
        Plan { start_xy: Vector2::zeros(), start_yaw: 0.0, stance_xy: Vector2::zeros(), stance_yaw, eps_0: 3.0, drives: true }
    }

    #[test]
    fn a_turn_beyond_the_entry_threshold_slides_until_it_is_below_the_exit_threshold() {
        let (robot, tick, refs) = setup();
        let s = SkidSettings::default();
        let mut skid = Skid::new(4);
        // Between the thresholds from rolling: still rolling.
        skid.update(&robot, &s, &tick, &refs, Some(&plan(0.2)));
        assert!(!skid.sliding);
        skid.update(&robot, &s, &tick, &refs, Some(&plan(1.0)));
        assert!(skid.sliding && skid.slides.iter().all(|&x| x));
        // Between the thresholds while sliding: still sliding.
        skid.update(&robot, &s, &tick, &refs, Some(&plan(0.2)));
        assert!(skid.sliding);
        skid.update(&robot, &s, &tick, &refs, Some(&plan(0.05)));
        assert!(!skid.sliding && skid.wheel_speed_ref.iter().all(|&w| w == 0.0));
    }

    #[test]
    fn the_yaw_rate_reference_and_the_wheel_speeds_follow_the_turn_and_their_limits() {
        let (robot, tick, mut refs) = setup();
        // The no-moment speed at the measured rate alone (zero at rest): the overspeed is all.
        let s = SkidSettings { reference_rate_share: 0.0, ..SkidSettings::default() };
        let mut skid = Skid::new(4);
        skid.update(&robot, &s, &tick, &refs, Some(&plan(1.0)));
        assert!((skid.yaw_rate_ref - s.yaw_rate_gain * 0.4).abs() < 1e-9);
        // A left turn from rest: the left wheels (y > 0) run backward, the right ones forward,
        // each with the rim overspeed of the rate error, and the standing wheels' friction is
        // the sliding friction along the slip the turn asks for.
        let centre = tick.base.world_from_frame.translation;
        for (i, c) in tick.contacts.iter().enumerate() {
            let arm = c.point - centre;
            let rim = s.overspeed_gain * skid.yaw_rate_ref;
            assert!((skid.wheel_speed_ref[i].abs() - rim / robot.spec.wheel_radius_m).abs() < 1e-9);
            assert!((skid.friction_per_normal[i].norm() - s.sliding_friction).abs() < 1e-12);
            let axis = c.wheel.world_from_frame.rotation * robot.model.joints()[robot.ids.wheel[i]].axis;
            let forward_x = axis.cross(&Vector3::z()).x * skid.wheel_speed_ref[i];
            assert!(forward_x * arm.y < 0.0, "wheel {i}: y {} rolls along x at {forward_x}", arm.y);
        }
        // Far behind the reference: the rate and the speeds clip.
        refs.trunk_yaw = 3.0;
        skid.update(&robot, &s, &tick, &refs, Some(&plan(3.0)));
        assert_eq!(skid.yaw_rate_ref, s.max_yaw_rate_rad_s);
        assert!(skid.wheel_speed_ref.iter().all(|w| w.abs() <= s.max_wheel_speed_rad_s));
    }

    /// The tick data of the stand pose with the base moving at `speed` m/s along x.
    fn moving_tick(robot: &Robot, speed: f64) -> TickData {
        turning_tick(robot, speed, 0.0)
    }

    /// ... and turning at `yaw_rate` rad/s, the joints still (a rigid motion).
    fn turning_tick(robot: &Robot, speed: f64, yaw_rate: f64) -> TickData {
        let q = robot.pose_q("stand").unwrap();
        let mut v = nalgebra::DVector::zeros(robot.model.nv());
        v[0] = speed;
        v[5] = yaw_rate;
        let mut tick = TickData::new(robot).unwrap();
        tick.update(robot, &q, &v, &[true; 4]).unwrap();
        tick
    }

    #[test]
    fn the_no_moment_speed_moves_from_the_measured_rate_to_the_reference_with_its_share() {
        let (robot, still, mut refs) = setup();
        let turn = plan(1.0);
        let speeds = |share: f64, tick: &TickData, refs: &References| {
            let s = SkidSettings { reference_rate_share: share, translation_gain: 0.0, ..SkidSettings::default() };
            let mut skid = Skid::new(4);
            skid.update(&robot, &s, tick, refs, Some(&turn));
            assert!(skid.sliding);
            skid.wheel_speed_ref.clone()
        };
        // At rest with a reference of 0.6 rad/s (clipped): the share moves each wheel's speed
        // linearly, and the reference's no-moment speed is not the rest's.
        let (w0, w5, w1) = (speeds(0.0, &still, &refs), speeds(0.5, &still, &refs), speeds(1.0, &still, &refs));
        for i in 0..4 {
            assert!((w5[i] - 0.5 * (w0[i] + w1[i])).abs() < 1e-12, "wheel {i}: {} {} {}", w0[i], w5[i], w1[i]);
            assert!((w1[i] - w0[i]).abs() > 0.1, "wheel {i}: {} against {}", w1[i], w0[i]);
        }
        // Turning rigidly at the reference's rate: the measured rate and the reference agree,
        // and so do the speeds at every share.
        refs.trunk_yaw = 0.0;
        refs.trunk_yaw_rate = 0.3;
        let turning = turning_tick(&robot, 0.0, 0.3);
        let (w0, w1) = (speeds(0.0, &turning, &refs), speeds(1.0, &turning, &refs));
        for i in 0..4 {
            assert!((w1[i] - w0[i]).abs() < 1e-9, "wheel {i}: {} against {}", w1[i], w0[i]);
        }
    }

    #[test]
    fn the_translation_hold_slows_the_rims_along_a_drift() {
        let (robot, _, refs) = setup();
        // The trunk drifts forward at 0.2 m/s against a standing reference.
        let drifting = moving_tick(&robot, 0.2);
        let turn = plan(1.0);
        let speeds = |gain: f64| {
            let s = SkidSettings { translation_gain: gain, ..SkidSettings::default() };
            let mut skid = Skid::new(4);
            skid.update(&robot, &s, &drifting, &refs, Some(&turn));
            assert!(skid.sliding);
            skid.wheel_speed_ref.clone()
        };
        let (free, held) = (speeds(0.0), speeds(2.0));
        for (i, c) in drifting.contacts.iter().enumerate() {
            let axis = c.wheel.world_from_frame.rotation * robot.model.joints()[robot.ids.wheel[i]].axis;
            let roll = axis.cross(&Vector3::z()).normalize();
            // Each rim's speed along x drops by the gain times the drift, 2 x 0.2 = 0.4 m/s
            // (within the speed limit).
            assert!(held[i].abs() < SkidSettings::default().max_wheel_speed_rad_s, "wheel {i}: {}", held[i]);
            let rim_change_x = (held[i] - free[i]) * robot.spec.wheel_radius_m * roll.x;
            assert!((rim_change_x + 0.4).abs() < 1e-6, "wheel {i}: the rim's speed along x changed by {rim_change_x} m/s");
        }
    }

    #[test]
    fn with_an_entry_speed_a_moving_trunk_keeps_rolling_and_a_sliding_one_keeps_sliding() {
        let (robot, _, refs) = setup();
        let (still, moving) = (moving_tick(&robot, 0.0), moving_tick(&robot, 0.5));
        assert!((moving.base.twist.fixed_rows::<2>(0).norm() - 0.5).abs() < 1e-9);
        let turn = plan(1.0);
        // Without either limit the turn slides at any speed.
        let free = SkidSettings { max_entry_speed_mps: f64::INFINITY, max_entry_velocity_error_mps: f64::INFINITY, ..SkidSettings::default() };
        let mut skid = Skid::new(4);
        skid.update(&robot, &free, &moving, &refs, Some(&turn));
        assert!(skid.sliding);
        let s = SkidSettings { max_entry_speed_mps: 0.2, ..free };
        let mut skid = Skid::new(4);
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(!skid.sliding, "entered at 0.5 m/s with a limit of 0.2");
        skid.update(&robot, &s, &still, &refs, Some(&turn));
        assert!(skid.sliding, "standing");
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(skid.sliding, "the speed does not end a turn");
    }

    #[test]
    fn by_default_a_trunk_off_its_velocity_reference_or_fast_keeps_rolling_and_one_that_follows_it_slides() {
        let (robot, _, mut refs) = setup();
        let moving = moving_tick(&robot, 0.5);
        let turn = plan(1.0);
        let s = SkidSettings::default();
        assert_eq!((s.max_entry_speed_mps, s.max_entry_velocity_error_mps), (0.6, 0.25));
        // 0.5 m/s against a standing reference: 0.5 m/s off it, beyond the default 0.25.
        let mut skid = Skid::new(4);
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(!skid.sliding, "entered 0.5 m/s off the reference");
        // The same speed with a reference driving at 0.4 m/s along x: 0.1 off, it slides.
        refs.trunk_velocity_xy = Vector2::new(0.4, 0.0);
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(skid.sliding, "0.1 m/s off the reference");
        // Once sliding, the error does not end the turn.
        refs.trunk_velocity_xy = Vector2::new(-0.5, 0.0);
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(skid.sliding, "the velocity error does not end a turn");
        // The same speed across the reference's direction: 0.64 m/s off it.
        let mut skid = Skid::new(4);
        refs.trunk_velocity_xy = Vector2::new(0.0, 0.4);
        skid.update(&robot, &s, &moving, &refs, Some(&turn));
        assert!(!skid.sliding, "0.64 m/s off a reference across the motion");
        // On the reference but faster than the entry speed: it keeps rolling.
        refs.trunk_velocity_xy = Vector2::new(0.8, 0.0);
        skid.update(&robot, &s, &moving_tick(&robot, 0.8), &refs, Some(&turn));
        assert!(!skid.sliding, "entered at 0.8 m/s");
    }

    #[test]
    fn no_plan_a_plan_that_does_not_drive_the_manipulation_phase_or_skid_steering_off_keeps_rolling() {
        let (robot, tick, mut refs) = setup();
        let mut s = SkidSettings::default();
        let mut skid = Skid::new(4);
        refs.phase_d = 0.4;
        skid.update(&robot, &s, &tick, &refs, Some(&plan(2.0)));
        assert!(!skid.sliding);
        refs.phase_d = 1.0;
        skid.update(&robot, &s, &tick, &refs, None);
        assert!(!skid.sliding);
        skid.update(&robot, &s, &tick, &refs, Some(&Plan { drives: false, ..plan(2.0) }));
        assert!(!skid.sliding);
        s.enabled = false;
        skid.update(&robot, &s, &tick, &refs, Some(&plan(2.0)));
        assert!(!skid.sliding);
    }
}
