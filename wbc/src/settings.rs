//! Controller settings: every gain, weight, priority and limit, read from TOML.
//!
//! Every table and field has a default (given in its doc line); unknown keys are refused so that
//! a misspelled key fails loudly instead of silently keeping the default.

use serde::{Deserialize, Serialize};

use crate::error::WbcError;

/// All settings of the whole-body controllers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WbcSettings {
    /// 6D EE pose task.
    pub ee: EeSettings,
    /// Trunk orientation (roll, pitch) and height task.
    pub trunk: TrunkSettings,
    /// Trunk motion for driving (x, y, yaw), following the loco-mani planner.
    pub drive: DriveSettings,
    /// Arm stow posture task (active in the locomotion phase).
    pub arm_stow: JointTaskSettings,
    /// Nominal wheel placement task (wheel centres at their stand positions in the base frame).
    pub wheel_placement: WheelPlacementSettings,
    /// Centre-of-mass task (horizontal, toward the centroid of the wheels in contact).
    pub com: ComSettings,
    /// Posture regularisation of all non-wheel joints toward the stand pose (weak: in the
    /// manipulation phase the arm is far from it by design).
    pub posture: JointTaskSettings,
    /// Wheel contacts: rolling constraint, friction cones, force bounds, force regularisation.
    pub contact: ContactSettings,
    /// Skid steering: turning in place with sliding wheels.
    pub skid: SkidSettings,
    /// Joint torque regularisation and limits.
    pub torque: TorqueSettings,
    /// Joint position and velocity limits as acceleration bounds.
    pub limits: LimitSettings,
    /// The seed's phase variable `D(eps_ref; mu, l)`.
    pub phase: PhaseSettings,
    /// Strict priorities of the hierarchical controller.
    pub hqp: HqpSettings,
    /// Clarabel solver settings.
    pub solver: SolverSettings,
    /// What the controller does when a solve fails.
    pub fallback: FallbackSettings,
}

impl Default for WbcSettings {
    fn default() -> Self {
        Self {
            ee: EeSettings::default(),
            trunk: TrunkSettings::default(),
            drive: DriveSettings::default(),
            arm_stow: JointTaskSettings { kp: 100.0, kd: 20.0, weight: 10.0 },
            wheel_placement: WheelPlacementSettings::default(),
            com: ComSettings::default(),
            posture: JointTaskSettings { kp: 50.0, kd: 14.0, weight: 0.01 },
            contact: ContactSettings::default(),
            skid: SkidSettings::default(),
            torque: TorqueSettings::default(),
            limits: LimitSettings::default(),
            phase: PhaseSettings::default(),
            hqp: HqpSettings::default(),
            solver: SolverSettings::default(),
            fallback: FallbackSettings::default(),
        }
    }
}

/// 6D EE pose task: `J_ee vdot = a_ff + kp e + kd (v_ref - v_ee) - Jdot v`, world-aligned,
/// with `e` the position error and the rotation log `log3(R_target R_ee')`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EeSettings {
    /// Position stiffness, 1/s^2 (default 150).
    pub kp_lin: f64,
    /// Position damping, 1/s (default 25).
    pub kd_lin: f64,
    /// Orientation stiffness, 1/s^2 (default 150).
    pub kp_ang: f64,
    /// Orientation damping, 1/s (default 25).
    pub kd_ang: f64,
    /// Weight in the weighted QP, scaled by `1 - D` (default 100).
    pub weight: f64,
    /// Position error is clipped to this norm before the PD, m (default 0.15): a far target
    /// pulls with bounded acceleration.
    pub max_error_m: f64,
    /// Rotation error is clipped to this angle before the PD, rad (default 0.5).
    pub max_error_rad: f64,
    /// Low-pass time constant of the reference velocity and acceleration estimated from
    /// successive targets (the feed-forward), s (default 0.02).
    pub feedforward_filter_s: f64,
}

impl Default for EeSettings {
    fn default() -> Self {
        Self {
            kp_lin: 150.0,
            kd_lin: 25.0,
            kp_ang: 150.0,
            kd_ang: 25.0,
            weight: 100.0,
            max_error_m: 0.15,
            max_error_rad: 0.5,
            feedforward_filter_s: 0.02,
        }
    }
}

/// Trunk roll, pitch and height task (world-aligned, base frame origin).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrunkSettings {
    /// Height of the base frame above the ground under the wheels, m (default 0.51, the stand pose).
    pub height_m: f64,
    /// Height stiffness, 1/s^2 (default 100).
    pub kp_height: f64,
    /// Height damping, 1/s (default 20).
    pub kd_height: f64,
    /// Roll/pitch stiffness, 1/s^2 (default 100).
    pub kp_rot: f64,
    /// Roll/pitch damping, 1/s (default 20).
    pub kd_rot: f64,
    /// Weight in the weighted QP (default 20).
    pub weight: f64,
}

impl Default for TrunkSettings {
    fn default() -> Self {
        Self { height_m: 0.51, kp_height: 100.0, kd_height: 20.0, kp_rot: 100.0, kd_rot: 20.0, weight: 20.0 }
    }
}

/// Trunk x, y and yaw task following the loco-mani planner's reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveSettings {
    /// Horizontal position stiffness, 1/s^2 (default 20).
    pub kp_xy: f64,
    /// Horizontal velocity damping, 1/s (default 9).
    pub kd_xy: f64,
    /// Yaw stiffness, 1/s^2 (default 20).
    pub kp_yaw: f64,
    /// Yaw damping, 1/s (default 9).
    pub kd_yaw: f64,
    /// Weight in the weighted QP (default 10).
    pub weight: f64,
    /// Horizontal distance from the base origin to the target at the final stance, m
    /// (default 0.75: the target is then within the arm's workspace in front of the trunk).
    pub stance_distance_m: f64,
    /// A target whose horizontal distance from the base origin is at most this is manipulated
    /// without driving, m (default 1.0), if it is also within `reach_yaw_rad` (below).
    pub reach_m: f64,
    /// ... and if both its bearing from the base and the trunk heading its orientation asks
    /// for (the yaw that makes the target's orientation the stand pose's EE orientation in the
    /// trunk) are within this of the current heading, rad (default 1.2). Otherwise the robot
    /// turns, in place or on the way to a stance.
    pub reach_yaw_rad: f64,
    /// How the stance's heading is chosen between facing the target and backing past it
    /// (default `target`).
    pub stance_heading: StanceHeading,
    /// A new plan starts when the target jumps by more than this between calls, m (default 0.25);
    /// smaller motions (a moving target) are tracked by the EE task alone.
    pub replan_jump_m: f64,
    /// Largest speed of the trunk reference, m/s (default 0.8).
    pub max_speed_mps: f64,
    /// Largest acceleration of the scheduled trunk position reference, m/s^2 (default 1.0;
    /// `inf` in TOML: the reference's speed may jump, as before). It smooths the reference
    /// where it would start at full speed, after the drive waited for its turn
    /// (`skid.drive_waits`), and makes it slow down so that it stops at the schedule's point.
    /// The schedule's own smoothstep peaks at `6 L / T^2` for a drive of `L` in `T`: below the
    /// limit on long drives (4.25 m in 6.1 s: 0.69 m/s^2), above it on short quick ones
    /// (1.25 m in 1.3 s: 4.4 m/s^2, where the speed limit already held the reference), on
    /// which the reference now lags the schedule.
    pub max_acceleration_mps2: f64,
    /// Largest yaw rate of the trunk reference, rad/s (default 0.8).
    pub max_yaw_rate_rad_s: f64,
    /// Horizontal position error clip, m (default 0.3).
    pub max_error_m: f64,
    /// Yaw error clip, rad (default 0.5).
    pub max_yaw_error_rad: f64,
    /// How the trunk reference is made (default `scheduled`).
    pub reference: TrunkReference,
}

/// How the planner chooses between facing a target and backing past it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StanceHeading {
    /// The final heading nearer the one the target's orientation asks for (a gripper pointing
    /// backward is faced, not reversed into).
    #[default]
    Target,
    /// The smaller turn from the current heading, whatever the target's orientation (the rule
    /// before `target`; with `reach_yaw_rad = 3.1416` the planner is the one the bundled `rfm`
    /// policy's expert used).
    ShorterTurn,
}

/// How the hierarchical controller solves a tick on which the wheels slide (skid steering).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HierarchyTurns {
    /// As one weighted QP, the weighted controller's tick with its weights (the `com` task
    /// included); strict priorities again once the wheels roll. With strict levels a sliding
    /// tick leaves the contact forces to the task level, which drives the normal forces of two
    /// diagonal wheels to their floor to make the yaw moment, and a torque limit that binds
    /// there is met by moving the arm, whose stow posture ranks below. Measured on the turns
    /// to a target 3 m to the side and 3 m behind, each from 8 starts (the stand pose and 7
    /// with one joint moved by 1 µrad): 8 of 8 each, 0.5-0.9 cm and 0.005-0.008 rad at the end,
    /// against 5 of 8 for `levels` on the quarter turn.
    #[default]
    Weighted,
    /// With the hierarchy's levels, the sliding contacts in every level's physics.
    Levels,
}

/// How the planner makes the trunk reference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrunkReference {
    /// The seed's schedule: a plan made when the target arrives, from the pose at that time to
    /// the stance, followed as `eps_ref` falls (arriving at `D = 1/2`), rate-limited; a target
    /// within reach holds the trunk where it stood when the target arrived.
    #[default]
    Scheduled,
    /// A function of the current state and command only (no plan, no memory): within
    /// `reach_m` the trunk reference is the trunk itself (the task only damps its motion);
    /// beyond it, toward the stance chosen from the current pose, turning first (the drive
    /// error fades out while the yaw error exceeds `max_yaw_error_rad`). This is what a learned
    /// policy, which sees neither the plan nor where the episode started, can imitate.
    Feedback,
}

impl Default for DriveSettings {
    fn default() -> Self {
        Self {
            kp_xy: 20.0,
            kd_xy: 9.0,
            kp_yaw: 20.0,
            kd_yaw: 9.0,
            weight: 10.0,
            stance_distance_m: 0.75,
            reach_m: 1.0,
            reach_yaw_rad: 1.2,
            stance_heading: StanceHeading::Target,
            replan_jump_m: 0.25,
            max_speed_mps: 0.8,
            max_acceleration_mps2: 1.0,
            max_yaw_rate_rad_s: 0.8,
            max_error_m: 0.3,
            max_yaw_error_rad: 0.5,
            reference: TrunkReference::Scheduled,
        }
    }
}

/// A joint-space PD task `qdd = kp (q_ref - q) - kd qd`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JointTaskSettings {
    /// Stiffness, 1/s^2.
    pub kp: f64,
    /// Damping, 1/s.
    pub kd: f64,
    /// Weight in the weighted QP.
    pub weight: f64,
}

impl Default for JointTaskSettings {
    fn default() -> Self {
        Self { kp: 50.0, kd: 14.0, weight: 1.0 }
    }
}

/// Wheel centres toward their stand-pose positions in the base frame (x, y only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WheelPlacementSettings {
    /// Stiffness, 1/s^2 (default 50).
    pub kp: f64,
    /// Damping, 1/s (default 14).
    pub kd: f64,
    /// Weight in the weighted QP, and within its level of the hierarchy (default 10). It also
    /// keeps the support polygon from skewing. At 5 the weighted controller's quarter turn (3 m
    /// to the side, the gripper along +x) fell from 6 of 8 starts (the stand pose and seven
    /// with one joint moved by 1 µrad): the robot stood on its left wheels while the arm
    /// reached. At 10 it succeeded from 7 of the 8 with Clarabel solving every QP, and from 5
    /// of 8 with `solver.direct_first` (the same optimum; the runs part by round-off), and the
    /// half turn from each start tried; with the centre-of-mass task ([`ComSettings`]) from 8
    /// of 8. At 20 the half turn fell.
    pub weight: f64,
    /// The target turns with the trunk (default false). With true the PD acts on the wheel's
    /// position in the trunk's frame: its velocity error is `w x T - v_rel` and the target's
    /// acceleration `alpha x T + w x (w x T)` is in the row (`T` the target, `w` and `alpha`
    /// the trunk's angular velocity and acceleration). With false the damping acts on the
    /// world-frame relative velocity, which brakes a turning robot's wheels against its
    /// trunk's yaw, and the trunk's angular acceleration is left out of the task, so the trunk
    /// may turn on its legs at no cost until the position error builds up. True turns by skid
    /// steering without the trunk's yaw swinging around the wheels' (`random_around`, first 60
    /// 8 s trials, before `settle_s`, seed 0, decimation 4, hierarchy with `skid.hierarchical`: 95.0 % success
    /// against 78.3 %, d_theta 0.058 rad against 0.096 rad), but it takes away the leg twist
    /// that turns on rolling wheels: four of the closed-loop turning tests (3 m to the side for
    /// both controllers; 3 m behind and the half-turn for the hierarchy) fail with it. So it
    /// is not the default yet.
    pub rotating_target: bool,
}

impl Default for WheelPlacementSettings {
    fn default() -> Self {
        Self { kp: 50.0, kd: 14.0, weight: 10.0, rotating_target: false }
    }
}

/// Centre-of-mass task: `(1/m) sum_i (f_ix, f_iy) = kp e + kd (v_ref - c')`, the horizontal
/// acceleration of the centre of mass `c`, which the contact forces alone set
/// (`m c'' = sum f + m g`, so the rows are exact and need no `Jdot v`), toward the centroid of
/// the wheels in contact plus the stand pose's offset of the centre of mass from it (turned with
/// the trunk's yaw: no error standing); `e` is that reference less `c`, horizontal, beyond a
/// dead band; `v_ref` the mean velocity of the wheel centres in contact.
///
/// Without it nothing keeps the centre of mass over the wheels while the arm reaches: the
/// weighted controller pitched onto its front wheels (the hind ones at their force floor) and
/// hit the ground with the EE or the base. Measured with the weighted controller, weight 30
/// against 0 (decimation 4, seed 0): `loco_mani` (20 trials) 80 % success against 50 %;
/// `random_around` (200 trials of 8 s, before `settle_s`) 100 % both, reached 68.5 % against 64.0 %, d_p 0.163 against
/// 0.205 m, d_theta 0.106 both, average power 208 against 164 W; the quarter turn (3 m to the
/// side, the gripper 80 degrees off the heading) from 8 of 8 starts moved by 1 µrad against 5
/// of 8, the half turn 8 of 8 both. Without the stand-pose offset the standing robot drifts
/// 2.6 cm in 10 s; weight 100 holds targets 2-4 cm off; damping alone or a dead band of
/// 0.05-0.1 m turned worse. In the hierarchy it is in no level by default: with it in the
/// first level (beside the trunk) `loco_mani` fell from 20 % to 0 % success, in the task
/// level to 15 %.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ComSettings {
    /// Stiffness, 1/s^2 (default 20).
    pub kp: f64,
    /// Damping, 1/s (default 9).
    pub kd: f64,
    /// Error clip, m (default 0.3).
    pub max_error_m: f64,
    /// Dead band, m (default 0): the stiffness acts on the part of the horizontal error beyond
    /// this distance, `e (1 - r/|e|)` for `|e| > r` and 0 inside.
    pub deadband_m: f64,
    /// Weight in the weighted QP, and within its level of the hierarchy if a level names it
    /// (default 30).
    pub weight: f64,
    /// The weight while the target is beyond the arm's reach from where the trunk stands
    /// (default none: `weight` everywhere). It ramps linearly from `weight` to this over
    /// `beyond_distance_m` of the target's horizontal distance from the base origin. While the
    /// robot turns and drives toward a far target, and while the arm reaches out from a trunk
    /// that has not got there, a higher weight keeps the centre of mass over the wheels; at the
    /// stance the lower weight keeps the precision. Measured through the policy's PD (the
    /// imitation's expert, 40 episodes of targets behind, 0.3-1.5 m away): with 300 here, 3
    /// failed and 30 reached the target, against 8 and 28 with 30 everywhere and 2 and 20 with
    /// 300 everywhere. A ramp over the target's bearing instead (from 1.0 to 1.4 rad) gave 7
    /// and 26: the falls come once the trunk has turned, and the target is within the bearing.
    pub weight_beyond: Option<f64>,
    /// The horizontal distances at which the ramp to `weight_beyond` starts and ends, m
    /// (default `[0.8, 1.0]`: the planner's `drive.reach_m` is 1.0 and its stance 0.75 m
    /// from the target).
    pub beyond_distance_m: [f64; 2],
}

impl Default for ComSettings {
    fn default() -> Self {
        Self {
            kp: 20.0,
            kd: 9.0,
            max_error_m: 0.3,
            deadband_m: 0.0,
            weight: 30.0,
            weight_beyond: None,
            beyond_distance_m: [0.8, 1.0],
        }
    }
}

impl ComSettings {
    /// The weight for a target at horizontal distance `distance_m` from the base origin.
    pub fn weight_at(&self, distance_m: f64) -> f64 {
        let Some(beyond) = self.weight_beyond else {
            return self.weight;
        };
        let [near, far] = self.beyond_distance_m;
        let s = ((distance_m - near) / (far - near)).clamp(0.0, 1.0);
        self.weight + s * (beyond - self.weight)
    }
}

/// Friction cone approximation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConeKind {
    /// The exact cone `||(f_x, f_y)|| <= mu f_z` as a Clarabel second-order cone.
    Soc,
    /// The inscribed pyramid `|f_x|, |f_y| <= mu / sqrt(2) f_z` (four linear rows), for comparison.
    Pyramid,
}

/// Wheel contact settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactSettings {
    /// Friction coefficient assumed by the cones (default 0.5: below the tyre's 0.6 for margin).
    pub friction: f64,
    /// Cone approximation, `soc` or `pyramid` (default `soc`).
    pub cone: ConeKind,
    /// Smallest normal force of a wheel in contact, N (default 10).
    pub normal_force_min_n: f64,
    /// Largest normal force of a wheel, N (default 600).
    pub normal_force_max_n: f64,
    /// Gain of the contact-point velocity in the rolling constraint, 1/s (default 10): the
    /// constraint asks `a_c = -k v_c`, which removes slip that integration leaves.
    pub slip_velocity_gain: f64,
    /// Weight of the force regularisation toward an even share of the weight (default 1e-3).
    pub force_weight: f64,
}

impl Default for ContactSettings {
    fn default() -> Self {
        Self {
            friction: 0.5,
            cone: ConeKind::Soc,
            normal_force_min_n: 10.0,
            normal_force_max_n: 600.0,
            slip_velocity_gain: 10.0,
            force_weight: 1e-3,
        }
    }
}

/// Skid steering. The wheels cannot steer and, rolling without slip, cannot turn the trunk
/// in place (every wheel off the turning centre would have to move sideways). While a plan
/// still has to turn by more than `enter_yaw_error_rad`, the contacts are modelled as
/// sliding: each tangential force is Coulomb friction `-mu_slide f_z u/|u|` against the
/// wheel's slip `u` (the velocity of its material point at the contact; where that is slower
/// than `min_slip_speed_mps`, the slip the turn asks for), only the normal direction keeps its
/// rolling row, and the wheels spin against each other, faster than a rigid turn would roll
/// them (`overspeed_gain`): the trunk turns because the overspinning wheels tilt their friction
/// toward their heading. The drive task is off while the contacts slide (the friction forces,
/// not the QP, move the trunk); rolling returns once the remaining turn is below
/// `exit_yaw_error_rad`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SkidSettings {
    /// Turn by skid steering in the weighted controller (default true; false keeps rolling
    /// contacts throughout, so the trunk turns only as far as its legs twist).
    pub enabled: bool,
    /// ... and in the hierarchical controller too (default true). Measured with
    /// `hierarchy_turns = "weighted"` (the default), against the hierarchy on rolling contacts
    /// (`false`, the default before), seed 0, decimation 4: `loco_mani` (20 trials) 70 %
    /// success against 20 % (the weighted controller: 80 %); `random_around` (200 trials of 8 s, before `settle_s`)
    /// 100 % success both, 82.0 % of the targets reached against 76.0 %, d_p 0.145 m against
    /// 0.270 m, d_theta 0.099 rad against 0.338 rad, nominal deviation 0.289 m against
    /// 0.675 m, at 200 W against 17 W (the wheels slip). With `hierarchy_turns = "levels"`
    /// the hierarchy fell in 20 % of the `random_around` trials, most in turns in place, and
    /// failed 70 % of `loco_mani`'s.
    pub hierarchical: bool,
    /// How the hierarchy solves the ticks on which the wheels slide (default `weighted`).
    pub hierarchy_turns: HierarchyTurns,
    /// Sliding starts when the plan's remaining turn exceeds this, rad (default 0.3).
    pub enter_yaw_error_rad: f64,
    /// ... and ends when it falls below this, rad (default 0.08).
    pub exit_yaw_error_rad: f64,
    /// The wheels slide only in the locomotion phase, `D >= min_phase_d` (default 0.5, where
    /// the plan arrives at its stance): in the manipulation phase the EE task turns the trunk
    /// on rolling wheels and twisting legs.
    pub min_phase_d: f64,
    /// Sliding friction coefficient of the tyre on the ground (default 0.6, the tyre's value;
    /// the cone of a sliding wheel widens to 1.25 times it so that the force is inside).
    pub sliding_friction: f64,
    /// Yaw-rate reference gain on the yaw error, 1/s (default 1.5); the reference also carries
    /// the planner's yaw rate.
    pub yaw_rate_gain: f64,
    /// Largest yaw-rate reference, rad/s (default 0.6).
    pub max_yaw_rate_rad_s: f64,
    /// Rim overspeed per yaw-rate error, m/s per rad/s (default 0.25). Each wheel's speed
    /// reference is the rim speed at which its Coulomb friction has no yaw moment at a turn
    /// rate between the wheels' measured one and the reference (`reference_rate_share`; the
    /// slip along the wheel's lever about the wheels' centroid), plus this gain times
    /// `yaw_rate_ref - yaw_rate` along its heading: the friction of an overspinning wheel
    /// tilts toward its heading and turns the trunk toward the reference. The translation
    /// hold (`translation_gain`) comes on top.
    pub overspeed_gain: f64,
    /// Where the no-moment rim speed is taken between the wheels' measured turn rate (0) and
    /// the yaw-rate reference (1) (default 0.5; 0 before). At the measured rate alone the
    /// reference follows every swing of the wheels' turn, and only the overspeed opposes it.
    pub reference_rate_share: f64,
    /// Translation hold, m/s of rim speed per m/s of the trunk's horizontal velocity error
    /// (default 5; 0: none, as before). Each wheel's speed reference adds this gain times
    /// `(v_ref - v) . c`, `c` its rolling direction: a trunk that drifts along a wheel's
    /// heading makes that wheel's slip, and so its friction, lean against the drift. While the
    /// wheels slide, the friction sets the trunk's translation, and the drive task is off.
    /// Before, only a stiff wheel-speed task held the trunk in place (`spin_gain` 20), and
    /// that stiffness made the turn a limit cycle: the heading swung 20-25 degrees either side
    /// of its mean at up to 3.7 rad/s, the legs' abduction by up to 0.57 rad. Measured with
    /// the four new values together (this, `reference_rate_share`, `spin_gain`,
    /// `min_slip_speed_mps`), against the old ones (seed 1, the first 40
    /// `random_around` trials, the weighted controller; the yaw's travel beyond its net turn
    /// in the first 8 s of the 24 trials turning more than 30 degrees): 100 degrees against
    /// 315, at 78 W against 124 W. The softer wheel speeds alone let the trunk slide off:
    /// 1.4 m in one trial, and `loco_mani` fell in more than half its cycles. Full figures in
    /// the policies' README ("The sliding turn without its limit cycle").
    pub translation_gain: f64,
    /// Largest wheel speed reference, rad/s (default 8).
    pub max_wheel_speed_rad_s: f64,
    /// Wheel speed tracking gain, 1/s (default 5; 20 before `translation_gain`). On the
    /// wheel's inertia (0.0093 kg m^2) this is 0.05 N m s/rad, against sliding friction
    /// torques of about 9 N m: the wheel's speed follows the ground's friction within a few
    /// physics steps, and the task's torque tilts that friction.
    pub spin_gain: f64,
    /// Weight of the wheel speed task in the weighted QP (default 1).
    pub spin_weight: f64,
    /// Below this slip speed the friction direction blends into the one the turn asks for,
    /// m/s (default 0.3; 0.05 before `translation_gain`). The measured slip's direction turns
    /// fastest where the slip is slow.
    pub min_slip_speed_mps: f64,
    /// Sliding starts only while the base's horizontal speed is at most this, m/s (default
    /// 0.6; `inf` in TOML: at any speed). Once sliding, the speed does not end it. A turn entered at
    /// speed gives up the translation the rolling wheels hold: with the hierarchy in
    /// `loco_mani` the trunk sprints after a turn that lagged its schedule, its heading
    /// overshoots by `enter_yaw_error_rad`, and sliding that starts again at 0.7-1.5 m/s made
    /// it fall in 4 of the 20 trials of seed 0. The turn the plan asks for at its stance starts below it (the
    /// weighted quarter turn of the closed-loop tests at 0.45 m/s). Measured, seed 0,
    /// decimation 4, against none: `loco_mani` the hierarchy 85 % against 70 %, the weighted
    /// controller 80 % both; `random_around` (200 trials) unchanged (the hierarchy 100 %, the
    /// weighted controller 99.0 %). At 0.2 the quarter turn's turn at the stance waits, and
    /// the EE then hits the ground; at 0.4 it ends 4.4 cm off against 1.0-1.1 cm.
    pub max_entry_speed_mps: f64,
    /// Sliding starts only while the base's horizontal velocity is within this of its
    /// reference's (`References::trunk_velocity_xy`), m/s (default 0.25; `inf` in TOML: at any
    /// velocity). Once sliding, the error does not end it. A trunk off its velocity reference
    /// is pushed by something the plan did not ask for, and a sliding turn then gives up the
    /// translation the rolling wheels still hold: the weighted controller tipped over so in
    /// `random_around`'s trial 84 of seed 0, where the arm's reach pushed the trunk to 0.5 m/s
    /// against a reference of 0.07 m/s and turned it by 0.3 rad. A turn the plan asks for
    /// while the trunk follows its reference, moving or not, still slides (the quarter turn's
    /// at its stance: 0.45 m/s against a reference of 0.28, 0.19 m/s off). With the feedback
    /// trunk reference (zero velocity) it is a second limit on the speed. Measured with both
    /// defaults against neither in the policies' README ("The turn's entry off the trunk's
    /// velocity reference").
    pub max_entry_velocity_error_mps: f64,
    /// The scheduled drive waits for the turn (default true; false: the schedule runs on
    /// through it, as before): while the wheels slide, the trunk position reference holds
    /// still, and after the turn it moves on toward the schedule's point at up to
    /// `drive.max_speed_mps`, speeding up by at most `drive.max_acceleration_mps2` (without
    /// that limit the wait costs `random_around` trials: the reference sets off at full speed
    /// while the trunk still swings from its turn). A turn that lags its schedule otherwise
    /// leaves the reference up to a metre ahead on the stance line, and once the heading
    /// comes round the trunk sprints after it (0.7-1.5 m/s; the drive task is off while
    /// sliding) and re-enters the turn overshooting. Measured on `loco_mani` in the policies'
    /// README ("The drive that waits for the turn").
    pub drive_waits: bool,
}

impl SkidSettings {
    /// How the hierarchy turns when skid steering applies to it (`enabled` and `hierarchical`),
    /// or `None` when it keeps rolling contacts.
    pub fn in_hierarchy(&self) -> Option<HierarchyTurns> {
        (self.enabled && self.hierarchical).then_some(self.hierarchy_turns)
    }
}

impl Default for SkidSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            hierarchical: true,
            hierarchy_turns: HierarchyTurns::Weighted,
            enter_yaw_error_rad: 0.3,
            exit_yaw_error_rad: 0.08,
            min_phase_d: 0.5,
            sliding_friction: 0.6,
            yaw_rate_gain: 1.5,
            max_yaw_rate_rad_s: 0.6,
            overspeed_gain: 0.25,
            reference_rate_share: 0.5,
            translation_gain: 5.0,
            max_wheel_speed_rad_s: 8.0,
            spin_gain: 5.0,
            spin_weight: 1.0,
            min_slip_speed_mps: 0.3,
            max_entry_speed_mps: 0.6,
            max_entry_velocity_error_mps: 0.25,
            drive_waits: true,
        }
    }
}

/// Joint torque settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TorqueSettings {
    /// Weight of the torque regularisation `||tau||^2` (default 1e-3).
    pub weight: f64,
    /// Fraction of each actuator's URDF effort limit the QP may use (default 0.95; the output is
    /// always clipped to the full limit).
    pub limit_fraction: f64,
}

impl Default for TorqueSettings {
    fn default() -> Self {
        Self { weight: 1e-3, limit_fraction: 0.95 }
    }
}

/// Joint position and velocity limits as acceleration bounds over a short horizon `h`:
/// `qdd <= 2 (q_max - q - qd h) / h^2` and `qdd <= (qd_max - qd) / h` (and the mirrored lower
/// bounds), widened by a slack that the controller minimises first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LimitSettings {
    /// Horizon `h`, s (default 0.1).
    pub horizon_s: f64,
    /// Bound on any joint acceleration, rad/s^2 (default 500).
    pub joint_acc_max_rad_s2: f64,
    /// Fraction of the URDF velocity limit used (default 0.9).
    pub velocity_fraction: f64,
    /// Weight of the squared slacks in the weighted QP and in the hierarchy's first level,
    /// relative to that level's task scale (default 1e4).
    pub slack_weight: f64,
}

impl Default for LimitSettings {
    fn default() -> Self {
        Self { horizon_s: 0.1, joint_acc_max_rad_s2: 500.0, velocity_fraction: 0.9, slack_weight: 1e4 }
    }
}

/// The seed's phase variable; `mu` and `l` in multiples of the robot's arm span `l_a`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhaseSettings {
    /// `mu / l_a` (default 2, the seed's recommendation).
    pub mu_arm_spans: f64,
    /// `l / l_a` (default 2, the seed's recommendation).
    pub l_arm_spans: f64,
}

impl Default for PhaseSettings {
    fn default() -> Self {
        Self { mu_arm_spans: 2.0, l_arm_spans: 2.0 }
    }
}

/// Task names understood in [`HqpSettings::levels`].
pub const TASK_NAMES: [&str; 10] =
    ["ee_pose", "trunk_posture", "drive", "arm_stow", "wheel_placement", "posture", "contact_force", "torque", "wheel_spin", "com"];

/// Strict priorities of the hierarchical QP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HqpSettings {
    /// Task names per level, highest priority first; within a level tasks are weighted by their
    /// weights. The physics (equations of motion, rolling, friction cones, force and torque
    /// bounds, joint limits) binds every level; the first level also minimises the joint-limit
    /// slacks, which the levels below keep.
    /// Default: `[["trunk_posture"], ["ee_pose", "drive", "wheel_placement", "wheel_spin"], ["arm_stow"],
    /// ["posture", "contact_force", "torque"]]`: balance first; then the EE with the trunk and
    /// wheels weighted beside it (with the EE strictly above them the base is free to chase
    /// the EE whenever the arm meets a joint limit, measured as a 0.3 m sway on the circle);
    /// then the stow posture; then regularisation. `wheel_spin` (the skid-steering wheel
    /// speeds, rows of zeros while the wheels roll) sits with the drive task it replaces.
    /// The regularisation keeps a level of its own although that costs a QP per tick: with
    /// it weighted inside the task level (`[["trunk_posture"], ["ee_pose", "drive",
    /// "wheel_placement", "wheel_spin", "arm_stow", "posture", "contact_force", "torque"]]`,
    /// 2 QPs instead of 3 in the manipulation phase, a tick 41 % shorter) `random_around`
    /// (200 trials of 8 s, before `settle_s`, seed 0, decimation 4) reached 58.0 % of the targets against 76.0 %, with
    /// d_p 0.366 m against 0.270 m and d_theta 0.400 rad against 0.338 rad.
    /// `com` is in no level by default. Measured with skid steering in the levels
    /// (`skid.hierarchy_turns = "levels"`), on the turn to a target 3 m to the side from 8
    /// starts (the stand pose and 7 with one joint moved by 1 µrad), and on `loco_mani` (20
    /// trials, seed 0, decimation 4):
    /// - beside `trunk_posture`: `loco_mani` 0 % success (without skid steering);
    /// - in the task level: the turn falls from every start within 2.2 s. Strictly above the
    ///   stow posture, the level moves the CoM with the arm (`arm_j1` at its limit in 0.5 s);
    /// - with `arm_stow` in the third level: no fall from any start, but every turn ends
    ///   5.6-10.7 cm off the target (the turn ends 0.27 rad short once the legs untwist, the
    ///   drive stops short of the stance and the arm meets its limits); `loco_mani` 30 % as
    ///   without it, most failures again in the turns at 4-7 s;
    /// - `arm_stow` moved into the task level: without `com` no turn survives (the trunk slides
    ///   off at about 1 m/s); with it 1 of 8 (the EE hits the ground at 10-11 s, when sliding
    ///   starts again in the manipulation phase), with the regularisation there too also 1 of 8.
    pub levels: Vec<Vec<String>>,
    /// Phase offset `a` of the phase-scaled tasks (`ee_pose` by `1 - D`, `arm_stow` by `D`,
    /// each ramped as `(x - a) / (1 - a)` and floored at 0), in both controllers (default
    /// 0.05). In the hierarchy a task whose scale is 0 is left out of its level: strict
    /// priority ignores weights, so a task only joins when its phase gives it a say.
    pub activation_min: f64,
    /// When a level below the first fails (`InsufficientProgress`, the iteration or time
    /// limit, ...), drop that level's tasks for the tick and go on with the levels below,
    /// rather than give the fallback (default false). The levels below then keep the levels
    /// above the failed one at their optimum, and the physics and every limit bind as
    /// always; only the failed level's tasks are left out of the tick, and the status says
    /// `Truncated` and names the level. Measured: on `random_around` (200 trials of 8 s, before `settle_s`, seed 0,
    /// decimation 4) it replaced the only 2 fallback ticks and changed no metric (d_theta
    /// 0.338 against 0.339 rad); in the closed-loop half turn with skid steering it replaced
    /// 5 fallback ticks by 10 truncated ones and the robot fell at 1.8 s, where with the
    /// fallback it completes the turn; that turn, though, succeeds only from the exact stand
    /// pose (see `skid.hierarchical`), so it decides nothing. The fallback stays the default
    /// until a measurement favours either.
    pub keep_levels_above: bool,
    /// Skip the first level's QP when its tasks can be met exactly (default true): the second
    /// level is solved with the first level's task rows held in their band around their
    /// targets and the joint-limit slacks at zero, which is the first level's optimum when
    /// that is feasible (a residual of zero and no slack). Only when that second level fails
    /// are the first level and the second solved as usual. Measured on the bench's standing
    /// tick: 2 QPs and 26.4 iterations per tick instead of 3 and 36.4 (median tick -27 %); on
    /// `random_around` (200 trials of 8 s, before `settle_s`, seed 0, decimation 4) every metric as without it, with
    /// 30 % less CPU.
    pub speculative_first_level: bool,
}

impl Default for HqpSettings {
    fn default() -> Self {
        let level = |names: &[&str]| names.iter().map(|s| s.to_string()).collect();
        Self {
            levels: vec![
                level(&["trunk_posture"]),
                level(&["ee_pose", "drive", "wheel_placement", "wheel_spin"]),
                level(&["arm_stow"]),
                level(&["posture", "contact_force", "torque"]),
            ],
            activation_min: 0.05,
            keep_levels_above: false,
            speculative_first_level: true,
        }
    }
}

/// Clarabel settings; the rest are Clarabel's defaults, with presolve and verbose off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSettings {
    /// Iteration limit per QP (default 50).
    pub max_iter: u32,
    /// Wall-time limit per QP, s (default 0.02, one 50 Hz period; set it to the control period
    /// on the robot). A solve that hits it is a failure and gives the fallback, so results
    /// then depend on the machine's speed: comparisons and tests raise it and rely on
    /// `max_iter`, which bounds the time as well.
    pub time_limit_s: f64,
    /// Absolute and relative duality-gap and feasibility tolerance (default 1e-8).
    pub tolerance: f64,
    /// Accept Clarabel's `AlmostSolved` (reduced accuracy) as a solution (default true); the
    /// torques are still checked for finiteness and limits.
    pub accept_almost_solved: bool,
    /// Rebuild the Clarabel problem every tick instead of updating its data (default false;
    /// kept to measure which is faster).
    pub rebuild_each_tick: bool,
    /// Weight of the Tikhonov term `||x||^2` that makes every QP strictly convex (default 1e-6).
    pub regularization: f64,
    /// Clarabel's iterative refinement of each KKT solve (default false: on the wqm it costs a
    /// third of the solve time, measured 1.26 -> 0.96 ms per weighted tick, and the solutions
    /// still satisfy the equations of motion to 1e-6 without it). Measured before the slack
    /// sign rows were removed; not re-measured since.
    pub iterative_refinement: bool,
    /// Solve each QP first with its inequalities left out (default true): the equality-
    /// constrained QP (equations of motion, rolling, and in the hierarchy the task rows of the
    /// levels above held at their optimum exactly rather than in their band; joint-limit
    /// slacks at zero) by a dense null-space method, kept when it satisfies every inequality
    /// and cone of the full problem to 1e-9, where it is the full QP's optimum (in the
    /// hierarchy up to the band of `1e-4` relative); Clarabel runs only when it does not.
    /// A declined direct solve costs its time on top of Clarabel's (about 0.1 ms). Measured
    /// (`tick_probe`, the bench's standing tick, where nothing binds): weighted tick 164 against
    /// 647 µs median, hierarchy 262 against 1682 µs; the seed's protocol (`random_around`, 1000
    /// 8 s trials each of hqp, wqp, rfm, seed 0, decimation 4) in 24 min 53 s instead of 48 min 59 s,
    /// the controllers' time 1116 s instead of 3546 s, every metric within the run-to-run
    /// spread. In the closed-loop turns the direct solve is kept on 30 % (quarter turn) to 89 %
    /// (half turn) of the ticks; what binds otherwise is named in `WbcStatus::direct_declined`
    /// (mostly a friction cone or the normal-force floor of a wheel, or an arm joint's limit).
    pub direct_first: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            time_limit_s: 0.02,
            tolerance: 1e-8,
            accept_almost_solved: true,
            rebuild_each_tick: false,
            regularization: 1e-6,
            iterative_refinement: false,
            direct_first: true,
        }
    }
}

/// Fallback when a solve fails or the input is bad: the last good torques, decayed, plus joint
/// damping, clipped to the effort limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FallbackSettings {
    /// Factor applied to the held torques at each consecutive fallback tick (default 0.995).
    pub decay: f64,
    /// Joint damping added in fallback, N m s/rad (default 2).
    pub damping_nm_s_rad: f64,
}

impl Default for FallbackSettings {
    fn default() -> Self {
        Self { decay: 0.995, damping_nm_s_rad: 2.0 }
    }
}

impl WbcSettings {
    /// Settings from TOML text; `name` names the source in errors. Missing keys keep their
    /// defaults; unknown keys and invalid values are errors.
    pub fn from_toml_str(text: &str, name: &str) -> Result<Self, WbcError> {
        let s: Self = toml::from_str(text).map_err(|e| WbcError::Settings { origin: name.to_string(), message: e.to_string() })?;
        s.validate().map_err(|message| WbcError::Settings { origin: name.to_string(), message })?;
        Ok(s)
    }

    /// Settings from a TOML file.
    pub fn from_toml_file(path: impl AsRef<std::path::Path>) -> Result<Self, WbcError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|e| WbcError::Settings { origin: path.display().to_string(), message: e.to_string() })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The settings as TOML (every field, defaults included).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks ranges; the message names the field and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let nonneg: [(&str, f64); 29] = [
            ("com.kp", self.com.kp),
            ("com.kd", self.com.kd),
            ("com.deadband_m", self.com.deadband_m),
            ("com.weight", self.com.weight),
            ("ee.kp_lin", self.ee.kp_lin),
            ("ee.kd_lin", self.ee.kd_lin),
            ("ee.kp_ang", self.ee.kp_ang),
            ("ee.kd_ang", self.ee.kd_ang),
            ("ee.weight", self.ee.weight),
            ("trunk.kp_height", self.trunk.kp_height),
            ("trunk.kd_height", self.trunk.kd_height),
            ("trunk.kp_rot", self.trunk.kp_rot),
            ("trunk.kd_rot", self.trunk.kd_rot),
            ("trunk.weight", self.trunk.weight),
            ("drive.kp_xy", self.drive.kp_xy),
            ("drive.kd_xy", self.drive.kd_xy),
            ("drive.kp_yaw", self.drive.kp_yaw),
            ("drive.kd_yaw", self.drive.kd_yaw),
            ("drive.weight", self.drive.weight),
            ("arm_stow.weight", self.arm_stow.weight),
            ("wheel_placement.weight", self.wheel_placement.weight),
            ("posture.weight", self.posture.weight),
            ("contact.force_weight", self.contact.force_weight),
            ("contact.slip_velocity_gain", self.contact.slip_velocity_gain),
            ("contact.normal_force_min_n", self.contact.normal_force_min_n),
            ("torque.weight", self.torque.weight),
            ("limits.slack_weight", self.limits.slack_weight),
            ("solver.regularization", self.solver.regularization),
            ("fallback.damping_nm_s_rad", self.fallback.damping_nm_s_rad),
        ];
        for (name, value) in nonneg {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("{name} = {value}: expected a finite value >= 0"));
            }
        }
        let positive: [(&str, f64); 24] = [
            ("com.max_error_m", self.com.max_error_m),
            ("ee.max_error_m", self.ee.max_error_m),
            ("ee.max_error_rad", self.ee.max_error_rad),
            ("ee.feedforward_filter_s", self.ee.feedforward_filter_s),
            ("trunk.height_m", self.trunk.height_m),
            ("drive.max_speed_mps", self.drive.max_speed_mps),
            ("drive.max_yaw_rate_rad_s", self.drive.max_yaw_rate_rad_s),
            ("drive.max_error_m", self.drive.max_error_m),
            ("drive.max_yaw_error_rad", self.drive.max_yaw_error_rad),
            ("drive.reach_yaw_rad", self.drive.reach_yaw_rad),
            ("contact.friction", self.contact.friction),
            ("skid.enter_yaw_error_rad", self.skid.enter_yaw_error_rad),
            ("skid.exit_yaw_error_rad", self.skid.exit_yaw_error_rad),
            ("skid.sliding_friction", self.skid.sliding_friction),
            ("skid.yaw_rate_gain", self.skid.yaw_rate_gain),
            ("skid.max_yaw_rate_rad_s", self.skid.max_yaw_rate_rad_s),
            ("skid.overspeed_gain", self.skid.overspeed_gain),
            ("skid.max_wheel_speed_rad_s", self.skid.max_wheel_speed_rad_s),
            ("skid.spin_gain", self.skid.spin_gain),
            ("skid.min_slip_speed_mps", self.skid.min_slip_speed_mps),
            ("limits.horizon_s", self.limits.horizon_s),
            ("limits.joint_acc_max_rad_s2", self.limits.joint_acc_max_rad_s2),
            ("phase.mu_arm_spans", self.phase.mu_arm_spans),
            ("phase.l_arm_spans", self.phase.l_arm_spans),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("{name} = {value}: expected a finite value > 0"));
            }
        }
        let a = self.drive.max_acceleration_mps2;
        if a.is_nan() || a <= 0.0 {
            return Err(format!("drive.max_acceleration_mps2 = {a}: expected an acceleration > 0 (inf: no limit), m/s^2"));
        }
        for (name, v) in [
            ("skid.max_entry_speed_mps", self.skid.max_entry_speed_mps),
            ("skid.max_entry_velocity_error_mps", self.skid.max_entry_velocity_error_mps),
        ] {
            if v.is_nan() || v < 0.0 {
                return Err(format!("{name} = {v}: expected a speed >= 0 (inf: no limit), m/s"));
            }
        }
        if let Some(w) = self.com.weight_beyond {
            if !(w.is_finite() && w >= 0.0) {
                return Err(format!("com.weight_beyond = {w}: expected a finite value >= 0"));
            }
        }
        let [near, far] = self.com.beyond_distance_m;
        if !(near.is_finite() && far.is_finite() && 0.0 <= near && near < far) {
            return Err(format!("com.beyond_distance_m = [{near}, {far}]: expected two increasing distances >= 0, m"));
        }
        if self.skid.exit_yaw_error_rad >= self.skid.enter_yaw_error_rad {
            return Err(format!(
                "skid.exit_yaw_error_rad = {} must be below skid.enter_yaw_error_rad = {}",
                self.skid.exit_yaw_error_rad, self.skid.enter_yaw_error_rad
            ));
        }
        if !(0.0..=1.0).contains(&self.skid.min_phase_d) {
            return Err(format!("skid.min_phase_d = {}: expected a value in [0, 1]", self.skid.min_phase_d));
        }
        for (name, v) in [("skid.spin_weight", self.skid.spin_weight), ("skid.translation_gain", self.skid.translation_gain)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v}: expected a finite value >= 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.skid.reference_rate_share) {
            return Err(format!(
                "skid.reference_rate_share = {}: expected a share in [0, 1] (0: the measured turn rate, 1: the reference)",
                self.skid.reference_rate_share
            ));
        }
        if self.contact.normal_force_max_n <= self.contact.normal_force_min_n {
            return Err(format!(
                "contact.normal_force_max_n = {} must exceed contact.normal_force_min_n = {}",
                self.contact.normal_force_max_n, self.contact.normal_force_min_n
            ));
        }
        let fractions = [
            ("torque.limit_fraction", self.torque.limit_fraction),
            ("limits.velocity_fraction", self.limits.velocity_fraction),
            ("fallback.decay", self.fallback.decay),
        ];
        for (name, value) in fractions {
            if !(value > 0.0 && value <= 1.0) {
                return Err(format!("{name} = {value}: expected a value in (0, 1]"));
            }
        }
        let positive = |x: f64| x > 0.0;
        if !positive(self.solver.time_limit_s) || self.solver.max_iter == 0 || !positive(self.solver.tolerance) {
            return Err("solver: time_limit_s, max_iter and tolerance must be > 0".to_string());
        }
        if !(0.0..1.0).contains(&self.hqp.activation_min) {
            return Err(format!("hqp.activation_min = {}: expected a value in [0, 1)", self.hqp.activation_min));
        }
        let mut seen = Vec::new();
        for level in &self.hqp.levels {
            if level.is_empty() {
                return Err("hqp.levels: a level is empty; remove it or name its tasks".to_string());
            }
            for name in level {
                if !TASK_NAMES.contains(&name.as_str()) {
                    return Err(format!("hqp.levels: unknown task '{name}'; valid tasks: {}", TASK_NAMES.join(", ")));
                }
                if seen.contains(name) {
                    return Err(format!("hqp.levels: task '{name}' appears in more than one place"));
                }
                seen.push(name.clone());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let s = WbcSettings::default();
        s.validate().unwrap();
        let back = WbcSettings::from_toml_str(&s.to_toml(), "round trip").unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn a_misspelled_key_is_refused_with_its_name() {
        let err = WbcSettings::from_toml_str("[ee]\nkp_linear = 3.0\n", "user.toml").unwrap_err().to_string();
        assert!(err.contains("kp_linear") && err.contains("user.toml"), "{err}");
    }

    #[test]
    fn an_unknown_task_in_the_hierarchy_lists_the_valid_ones() {
        let err = WbcSettings::from_toml_str("[hqp]\nlevels = [[\"ee\"]]\n", "x").unwrap_err().to_string();
        assert!(err.contains("unknown task 'ee'") && err.contains("ee_pose"), "{err}");
    }

    #[test]
    fn the_com_weight_beyond_reach_is_checked_and_ramps_with_the_distance() {
        let err = WbcSettings::from_toml_str("[com]\nweight_beyond = -1.0\n", "x").unwrap_err().to_string();
        assert!(err.contains("com.weight_beyond"), "{err}");
        for window in ["[1.0, 0.8]", "[-0.1, 1.0]", "[0.8, 0.8]"] {
            let err = WbcSettings::from_toml_str(&format!("[com]\nbeyond_distance_m = {window}\n"), "x").unwrap_err().to_string();
            assert!(err.contains("com.beyond_distance_m") && err.contains("increasing"), "{window}: {err}");
        }
        let c = ComSettings { weight: 10.0, weight_beyond: Some(110.0), beyond_distance_m: [1.0, 2.0], ..ComSettings::default() };
        for (d, w) in [(0.0, 10.0), (1.0, 10.0), (1.5, 60.0), (2.0, 110.0), (5.0, 110.0)] {
            assert!((c.weight_at(d) - w).abs() < 1e-9, "distance {d}: {} against {w}", c.weight_at(d));
        }
        assert_eq!(ComSettings::default().weight_at(3.0), ComSettings::default().weight);
    }

    #[test]
    fn out_of_range_values_name_the_field() {
        let err = WbcSettings::from_toml_str("[contact]\nfriction = -1.0\n", "x").unwrap_err().to_string();
        assert!(err.contains("contact.friction"), "{err}");
        let err = WbcSettings::from_toml_str("[contact]\nnormal_force_max_n = 1.0\n", "x").unwrap_err().to_string();
        assert!(err.contains("normal_force_max_n"), "{err}");
        for key in ["max_entry_speed_mps", "max_entry_velocity_error_mps"] {
            for bad in ["-0.1", "nan"] {
                let err = WbcSettings::from_toml_str(&format!("[skid]\n{key} = {bad}\n"), "x").unwrap_err().to_string();
                assert!(err.contains(&format!("skid.{key}")) && err.contains(">= 0"), "{key} = {bad}: {err}");
            }
        }
        let off = WbcSettings::from_toml_str("[skid]\nmax_entry_speed_mps = inf\nmax_entry_velocity_error_mps = inf\n", "x").unwrap();
        assert_eq!((off.skid.max_entry_speed_mps, off.skid.max_entry_velocity_error_mps), (f64::INFINITY, f64::INFINITY));
        for bad in ["0.0", "-1.0", "nan"] {
            let err = WbcSettings::from_toml_str(&format!("[drive]\nmax_acceleration_mps2 = {bad}\n"), "x").unwrap_err().to_string();
            assert!(err.contains("drive.max_acceleration_mps2") && err.contains("> 0"), "{bad}: {err}");
        }
        let before = WbcSettings::from_toml_str("[drive]\nmax_acceleration_mps2 = inf\n[skid]\ndrive_waits = false\n", "x").unwrap();
        assert_eq!((before.drive.max_acceleration_mps2, before.skid.drive_waits), (f64::INFINITY, false));
        for (key, bad, expected) in [
            ("translation_gain", "-1.0", ">= 0"),
            ("translation_gain", "nan", ">= 0"),
            ("reference_rate_share", "1.5", "[0, 1]"),
            ("reference_rate_share", "nan", "[0, 1]"),
        ] {
            let err = WbcSettings::from_toml_str(&format!("[skid]\n{key} = {bad}\n"), "x").unwrap_err().to_string();
            assert!(err.contains(&format!("skid.{key}")) && err.contains(expected), "{key} = {bad}: {err}");
        }
    }

    #[test]
    fn partial_files_keep_the_other_defaults() {
        let s = WbcSettings::from_toml_str("[ee]\nkp_lin = 42.0\n[contact]\ncone = \"pyramid\"\n", "x").unwrap();
        assert_eq!(s.ee.kp_lin, 42.0);
        assert_eq!(s.ee.kd_lin, EeSettings::default().kd_lin);
        assert_eq!(s.contact.cone, ConeKind::Pyramid);
    }
}
