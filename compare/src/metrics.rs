//! The seed's evaluation metrics (Section V), per trial and over trials.
//!
//! Per control step the runner pushes a [`StepSample`]; [`TrialMetrics::finish`] turns a trial
//! into a [`TrialSummary`], and [`summarize`] aggregates trials the way the seed does: failed
//! trials count only toward the success rate and are excluded from every other metric.
//!
//! Definitions (the seed's symbols):
//! - failure: projected-gravity z > -0.1, base height < 0.2 m, EE or base in collision (the
//!   simulator's `Failure`, recorded by the runner);
//! - average power: `sum_j |tau_j qdot_j|` over all joints, averaged over the trial's steps, W;
//! - average joint acceleration: `|qddot_j|` averaged over all joints and steps, rad/s^2, with
//!   `qddot` the difference of successive joint velocities over the step;
//! - EE position error `d_p = ||p* - p||`, m; EE orientation error as the geodesic angle
//!   `d_theta = ||log3(R* R')||`, rad, and the seed's written form `||log(R* R')||_F` (the
//!   Frobenius norm of the skew matrix, which is `sqrt(2) d_theta`) in its own column;
//!   both averaged over the evaluation window (the steps at or after `window_start_s`, set by
//!   the scenario: the hold phase after `eps_ref` reached zero);
//! - SE(3) distance `a1 d_theta + a2 d_p` with `a1 = 1`, `a2 = 2` and the geodesic `d_theta`
//!   (this is how the seed's Table II column follows from its other two columns);
//! - nominal deviation `1/T sum_t sum_wheels |p_i - p_n,i|` with `p_i` the wheel's xy in the
//!   base frame and `p_n,i` its nominal xy, m;
//! - reached: every target of the trial (a trial may move its target, see
//!   [`TrialMetrics::start_segment`]) was within `d_p < 0.05 m` and `d_theta < 0.1 rad` at some
//!   step while it was the target; `time_to_reach_s` is the longest time from a target's start
//!   to its first such step (for one target: the time from the trial's start).
//!
//! The runner samples these at its log rate (the rows of `steps.csv`), so that a notebook
//! recomputes `trials.csv` from `steps.csv` exactly; QP solve times and fallbacks are recorded
//! at every controller call ([`TrialMetrics::record_control`]).

use nalgebra::Vector2;
use wqm_models::{spatial::log3, SE3};

/// EE within this distance counts as reached, m.
pub const REACHED_POSITION_M: f64 = 0.05;
/// EE within this angle counts as reached, rad.
pub const REACHED_ANGLE_RAD: f64 = 0.1;
/// Weight `a1` of the orientation error in the SE(3) distance.
pub const SE3_A1: f64 = 1.0;
/// Weight `a2` of the position error in the SE(3) distance.
pub const SE3_A2: f64 = 2.0;

/// Position and orientation errors between an EE pose and its target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseError {
    /// `||p* - p||`, m.
    pub position_m: f64,
    /// Geodesic angle `||log3(R* R')||`, rad.
    pub angle_rad: f64,
    /// The seed's `||log(R* R')||_F` (Frobenius norm of the skew matrix), `sqrt(2)` times the angle.
    pub frobenius: f64,
}

impl PoseError {
    /// Errors of `world_from_ee` against `world_from_target`.
    pub fn between(world_from_target: &SE3, world_from_ee: &SE3) -> Self {
        let angle = log3(&(world_from_target.rotation * world_from_ee.rotation.transpose())).norm();
        Self {
            position_m: (world_from_target.translation - world_from_ee.translation).norm(),
            angle_rad: angle,
            frobenius: std::f64::consts::SQRT_2 * angle,
        }
    }

    /// The SE(3) distance `a1 d_theta + a2 d_p`.
    pub fn se3_distance(&self) -> f64 {
        SE3_A1 * self.angle_rad + SE3_A2 * self.position_m
    }
}

/// What the metrics need from one control step.
#[derive(Clone, Debug)]
pub struct StepSample<'a> {
    /// Time, s.
    pub t_s: f64,
    /// Joint torques applied, model joint order, N m.
    pub tau_nm: &'a [f64],
    /// Joint velocities, model joint order, rad/s.
    pub qdot: &'a [f64],
    /// EE pose in the world.
    pub world_from_ee: SE3,
    /// EE target in the world.
    pub world_from_target: SE3,
    /// Wheel-centre xy in the base frame, wheel order, m.
    pub wheel_xy_base: &'a [Vector2<f64>],
}

/// Per-trial results (one row of `trials.csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct TrialSummary {
    /// No failure condition held during the trial.
    pub success: bool,
    /// The seed's failure condition that ended the trial, if any.
    pub failure_reason: Option<String>,
    /// The EE was reached at some step.
    pub reached: bool,
    /// Time of the first reached step, s.
    pub time_to_reach_s: Option<f64>,
    /// Mean position error over the evaluation window, m.
    pub ee_pos_err_m: f64,
    /// Mean geodesic orientation error over the evaluation window, rad.
    pub ee_rot_err_rad: f64,
    /// Mean `||log(R* R')||_F` over the evaluation window.
    pub ee_rot_err_frob: f64,
    /// `a1 ee_rot_err_rad + a2 ee_pos_err_m`.
    pub se3_dist: f64,
    /// Mean power over the trial, W.
    pub avg_power_w: f64,
    /// Mean |joint acceleration| over joints and steps, rad/s^2.
    pub avg_joint_acc_rad_s2: f64,
    /// Mean over steps of the summed wheel xy deviations, m.
    pub nominal_dev_m: f64,
    /// Mean QP solve time, us (`None` without a QP).
    pub qp_solve_mean_us: Option<f64>,
    /// Largest QP solve time, us.
    pub qp_solve_max_us: Option<f64>,
    /// Controller calls that returned the fallback's torques.
    pub fallback_steps: usize,
    /// Controller calls in the trial.
    pub control_steps: usize,
    /// Sampled steps in the trial.
    pub steps: usize,
    /// Sum of the RFM reward over the sampled steps (the seed's reward as a score for every
    /// controller; see `wqm_policy::rfm`).
    pub rfm_return: f64,
}

/// Accumulates one trial.
#[derive(Clone, Debug)]
pub struct TrialMetrics {
    window_start_s: f64,
    nominal_xy: Vec<Vector2<f64>>,
    last_qdot: Option<(f64, Vec<f64>)>,
    steps: usize,
    power_sum: f64,
    acc_sum: f64,
    acc_steps: usize,
    dev_sum: f64,
    window_steps: usize,
    pos_sum: f64,
    ang_sum: f64,
    frob_sum: f64,
    segment_start_s: f64,
    segment_reached: bool,
    all_reached: bool,
    time_to_reach: f64,
    solve_sum: f64,
    solve_max: f64,
    solve_n: usize,
    fallbacks: usize,
    controls: usize,
    rfm_return: f64,
    failure: Option<String>,
}

impl TrialMetrics {
    /// A trial whose tracking errors are averaged from `window_start_s` on, with the wheels'
    /// nominal xy in the base frame.
    pub fn new(window_start_s: f64, nominal_xy: Vec<Vector2<f64>>) -> Self {
        Self {
            window_start_s,
            nominal_xy,
            last_qdot: None,
            steps: 0,
            power_sum: 0.0,
            acc_sum: 0.0,
            acc_steps: 0,
            dev_sum: 0.0,
            window_steps: 0,
            pos_sum: 0.0,
            ang_sum: 0.0,
            frob_sum: 0.0,
            segment_start_s: 0.0,
            segment_reached: false,
            all_reached: true,
            time_to_reach: 0.0,
            solve_sum: 0.0,
            solve_max: 0.0,
            solve_n: 0,
            fallbacks: 0,
            controls: 0,
            rfm_return: 0.0,
            failure: None,
        }
    }

    /// A new target becomes active at `t_s` (the first one is active from 0 without a call):
    /// the previous one counts as reached only if it was.
    pub fn start_segment(&mut self, t_s: f64) {
        self.all_reached &= self.segment_reached;
        self.segment_reached = false;
        self.segment_start_s = t_s;
    }

    /// Adds the RFM reward of a sampled step.
    pub fn add_reward(&mut self, r: f64) {
        self.rfm_return += r;
    }

    /// One controller call: its QP solve time, s (`None` without a QP), and whether it fell back.
    pub fn record_control(&mut self, solve_time_s: Option<f64>, fallback: bool) {
        self.controls += 1;
        if let Some(t) = solve_time_s {
            self.solve_sum += t;
            self.solve_max = self.solve_max.max(t);
            self.solve_n += 1;
        }
        if fallback {
            self.fallbacks += 1;
        }
    }

    /// Adds one control step.
    pub fn push(&mut self, s: &StepSample<'_>) {
        self.steps += 1;
        self.power_sum += s
            .tau_nm
            .iter()
            .zip(s.qdot)
            .map(|(t, w)| (t * w).abs())
            .sum::<f64>();
        if let Some((t0, last)) = &self.last_qdot {
            let dt = s.t_s - t0;
            if dt > 0.0 && !last.is_empty() {
                let mean = last
                    .iter()
                    .zip(s.qdot)
                    .map(|(a, b)| ((b - a) / dt).abs())
                    .sum::<f64>()
                    / last.len() as f64;
                self.acc_sum += mean;
                self.acc_steps += 1;
            }
        }
        match &mut self.last_qdot {
            Some((t, v)) => {
                *t = s.t_s;
                v.clear();
                v.extend_from_slice(s.qdot);
            }
            None => self.last_qdot = Some((s.t_s, s.qdot.to_vec())),
        }
        self.dev_sum += s
            .wheel_xy_base
            .iter()
            .zip(&self.nominal_xy)
            .map(|(p, n)| (p - n).norm())
            .sum::<f64>();
        let e = PoseError::between(&s.world_from_target, &s.world_from_ee);
        if !self.segment_reached
            && e.position_m < REACHED_POSITION_M
            && e.angle_rad < REACHED_ANGLE_RAD
        {
            self.segment_reached = true;
            self.time_to_reach = self.time_to_reach.max(s.t_s - self.segment_start_s);
        }
        if s.t_s >= self.window_start_s {
            self.window_steps += 1;
            self.pos_sum += e.position_m;
            self.ang_sum += e.angle_rad;
            self.frob_sum += e.frobenius;
        }
    }

    /// Records the failure that ended the trial (the first one is kept).
    pub fn fail(&mut self, reason: impl Into<String>) {
        self.failure.get_or_insert(reason.into());
    }

    /// The trial's summary.
    pub fn finish(&self) -> TrialSummary {
        let mean = |sum: f64, n: usize| if n > 0 { sum / n as f64 } else { f64::NAN };
        let pos = mean(self.pos_sum, self.window_steps);
        let ang = mean(self.ang_sum, self.window_steps);
        let reached = self.all_reached && self.segment_reached;
        TrialSummary {
            success: self.failure.is_none(),
            failure_reason: self.failure.clone(),
            reached,
            time_to_reach_s: reached.then_some(self.time_to_reach),
            ee_pos_err_m: pos,
            ee_rot_err_rad: ang,
            ee_rot_err_frob: mean(self.frob_sum, self.window_steps),
            se3_dist: SE3_A1 * ang + SE3_A2 * pos,
            avg_power_w: mean(self.power_sum, self.steps),
            avg_joint_acc_rad_s2: mean(self.acc_sum, self.acc_steps),
            nominal_dev_m: mean(self.dev_sum, self.steps),
            qp_solve_mean_us: (self.solve_n > 0)
                .then(|| 1e6 * self.solve_sum / self.solve_n as f64),
            qp_solve_max_us: (self.solve_n > 0).then_some(1e6 * self.solve_max),
            fallback_steps: self.fallbacks,
            control_steps: self.controls,
            steps: self.steps,
            rfm_return: self.rfm_return,
        }
    }
}

/// One controller's results over a set of trials (one row of the summary table).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Trials run.
    pub trials: usize,
    /// `(N - F) / N`, in [0, 1].
    pub success_rate: f64,
    /// Fraction of successful trials that reached the target.
    pub reached_rate: f64,
    /// Means over the successful trials (NaN when none succeeded).
    pub ee_pos_err_m: f64,
    /// Mean geodesic orientation error, rad.
    pub ee_rot_err_rad: f64,
    /// Mean Frobenius form.
    pub ee_rot_err_frob: f64,
    /// Mean SE(3) distance.
    pub se3_dist: f64,
    /// Mean power, W.
    pub avg_power_w: f64,
    /// Mean joint acceleration, rad/s^2.
    pub avg_joint_acc_rad_s2: f64,
    /// Mean nominal deviation, m.
    pub nominal_dev_m: f64,
    /// Standard deviation of the position error over successful trials, m.
    pub ee_pos_err_std_m: f64,
    /// Standard deviation of the orientation error, rad.
    pub ee_rot_err_std_rad: f64,
    /// Mean time to reach over the successful trials that reached, s.
    pub time_to_reach_s: f64,
    /// Mean QP solve time over every controller call of every trial (failed ones too), us.
    pub qp_solve_mean_us: Option<f64>,
    /// Largest QP solve time of any call, us.
    pub qp_solve_max_us: Option<f64>,
    /// Controller calls that fell back, over every trial.
    pub fallback_steps: usize,
    /// Mean RFM return over the successful trials.
    pub rfm_return: f64,
}

/// Aggregates trials as the seed does: failures count toward the success rate only.
pub fn summarize(trials: &[TrialSummary]) -> Summary {
    let ok: Vec<&TrialSummary> = trials.iter().filter(|t| t.success).collect();
    let n = ok.len();
    let mean = |f: &dyn Fn(&TrialSummary) -> f64| {
        if n > 0 {
            ok.iter().map(|t| f(t)).sum::<f64>() / n as f64
        } else {
            f64::NAN
        }
    };
    let std = |f: &dyn Fn(&TrialSummary) -> f64| {
        if n == 0 {
            return f64::NAN;
        }
        let m = ok.iter().map(|t| f(t)).sum::<f64>() / n as f64;
        (ok.iter().map(|t| (f(t) - m).powi(2)).sum::<f64>() / n as f64).sqrt()
    };
    Summary {
        trials: trials.len(),
        success_rate: if trials.is_empty() {
            f64::NAN
        } else {
            n as f64 / trials.len() as f64
        },
        reached_rate: if n > 0 {
            ok.iter().filter(|t| t.reached).count() as f64 / n as f64
        } else {
            f64::NAN
        },
        ee_pos_err_m: mean(&|t| t.ee_pos_err_m),
        ee_rot_err_rad: mean(&|t| t.ee_rot_err_rad),
        ee_rot_err_frob: mean(&|t| t.ee_rot_err_frob),
        se3_dist: mean(&|t| t.se3_dist),
        avg_power_w: mean(&|t| t.avg_power_w),
        avg_joint_acc_rad_s2: mean(&|t| t.avg_joint_acc_rad_s2),
        nominal_dev_m: mean(&|t| t.nominal_dev_m),
        ee_pos_err_std_m: std(&|t| t.ee_pos_err_m),
        ee_rot_err_std_rad: std(&|t| t.ee_rot_err_rad),
        time_to_reach_s: {
            let r: Vec<f64> = ok.iter().filter_map(|t| t.time_to_reach_s).collect();
            if r.is_empty() {
                f64::NAN
            } else {
                r.iter().sum::<f64>() / r.len() as f64
            }
        },
        qp_solve_mean_us: {
            // Weighted by calls: the mean over every call, not the mean of trial means.
            let (sum, n) = trials
                .iter()
                .filter_map(|t| {
                    t.qp_solve_mean_us
                        .map(|m| (m * t.control_steps as f64, t.control_steps))
                })
                .fold((0.0, 0usize), |a, b| (a.0 + b.0, a.1 + b.1));
            (n > 0).then(|| sum / n as f64)
        },
        qp_solve_max_us: trials
            .iter()
            .filter_map(|t| t.qp_solve_max_us)
            .reduce(f64::max),
        fallback_steps: trials.iter().map(|t| t.fallback_steps).sum(),
        rfm_return: mean(&|t| t.rfm_return),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};
    use wqm_models::spatial::exp3;

    fn pose(x: f64, angle_z: f64) -> SE3 {
        SE3::new(
            exp3(&Vector3::new(0.0, 0.0, angle_z)),
            Vector3::new(x, 0.0, 0.0),
        )
    }

    #[test]
    fn pose_errors_are_the_distance_the_geodesic_angle_and_its_frobenius_form() {
        let e = PoseError::between(&pose(0.3, 0.2), &pose(0.0, 0.0));
        assert!((e.position_m - 0.3).abs() < 1e-15);
        assert!((e.angle_rad - 0.2).abs() < 1e-12);
        // ||[w]x||_F = sqrt(2) |w|, computed from the matrix itself.
        let w = Vector3::new(0.0, 0.0, 0.2);
        let skew = wqm_models::spatial::skew(&w);
        assert!((e.frobenius - skew.norm()).abs() < 1e-12);
        assert!((e.se3_distance() - (0.2 + 2.0 * 0.3)).abs() < 1e-12);
    }

    #[test]
    fn the_se3_column_of_the_seeds_table_ii_follows_from_a1_1_a2_2() {
        // Fixed points: 0.028 m and 0.089 rad -> 0.145; spatial circle 0.048 m, 0.085 rad -> 0.181.
        for (dp, dth, se3) in [(0.028, 0.089, 0.145), (0.048, 0.085, 0.181)] {
            assert!((SE3_A1 * dth + SE3_A2 * dp - se3).abs() < 1e-12);
        }
    }

    /// A synthetic trial: 4 steps of 0.1 s, two joints, one wheel.
    fn synthetic() -> TrialMetrics {
        let mut m = TrialMetrics::new(0.2, vec![Vector2::new(0.3, 0.2)]);
        let target = pose(1.0, 0.0);
        let steps = [
            // t, tau, qdot, ee x, ee angle, wheel xy
            (0.0, [2.0, -1.0], [1.0, 1.0], 0.0, 0.5, [0.3, 0.2]),
            (0.1, [2.0, 1.0], [2.0, -1.0], 0.5, 0.3, [0.4, 0.2]),
            (0.2, [0.0, 4.0], [2.0, 0.5], 0.96, 0.05, [0.3, 0.5]),
            (0.3, [1.0, 1.0], [0.0, 0.5], 0.98, 0.02, [0.0, 0.6]),
        ];
        for (k, (t, tau, qd, x, ang, w)) in steps.iter().enumerate() {
            m.push(&StepSample {
                t_s: *t,
                tau_nm: tau,
                qdot: qd,
                world_from_ee: pose(*x, *ang),
                world_from_target: target,
                wheel_xy_base: &[Vector2::new(w[0], w[1])],
            });
            m.record_control(Some(1e-4 * (k + 1) as f64), k == 1);
        }
        m
    }

    #[test]
    fn per_trial_metrics_match_hand_computed_values() {
        let s = synthetic().finish();
        // Power: (2 + 1) + (4 + 1) + (0 + 2) + (0 + 0.5) = 10.5 over 4 steps.
        assert!((s.avg_power_w - 10.5 / 4.0).abs() < 1e-12);
        // Accelerations (mean |dqdot| / dt over 2 joints): (10 + 20) / 2, (0 + 15) / 2, (20 + 0) / 2.
        assert!((s.avg_joint_acc_rad_s2 - (15.0 + 7.5 + 10.0) / 3.0).abs() < 1e-9);
        // Nominal deviation: 0, 0.1, 0.3, sqrt(0.09 + 0.16) = 0.5 over 4 steps.
        assert!((s.nominal_dev_m - 0.9 / 4.0).abs() < 1e-12);
        // Window from 0.2 s: position errors 0.04, 0.02; angles 0.05, 0.02.
        assert!((s.ee_pos_err_m - 0.03).abs() < 1e-12);
        assert!((s.ee_rot_err_rad - 0.035).abs() < 1e-12);
        assert!((s.ee_rot_err_frob - 0.035 * std::f64::consts::SQRT_2).abs() < 1e-12);
        assert!((s.se3_dist - (0.035 + 2.0 * 0.03)).abs() < 1e-12);
        // Reached first at 0.2 s (0.04 m < 0.05, 0.05 rad < 0.1).
        assert_eq!(s.time_to_reach_s, Some(0.2));
        assert!(s.reached && s.success && s.failure_reason.is_none());
        assert!((s.qp_solve_mean_us.unwrap() - 250.0).abs() < 1e-9);
        assert!((s.qp_solve_max_us.unwrap() - 400.0).abs() < 1e-9);
        assert_eq!((s.fallback_steps, s.control_steps, s.steps), (1, 4, 4));
    }

    #[test]
    fn a_moved_target_must_be_reached_again_and_the_slowest_reach_counts() {
        let mut m = TrialMetrics::new(0.0, vec![]);
        let sample = |m: &mut TrialMetrics, t: f64, x: f64, target: f64| {
            m.push(&StepSample {
                t_s: t,
                tau_nm: &[],
                qdot: &[],
                world_from_ee: pose(x, 0.0),
                world_from_target: pose(target, 0.0),
                wheel_xy_base: &[],
            })
        };
        sample(&mut m, 0.0, 0.0, 0.5);
        sample(&mut m, 0.5, 0.48, 0.5); // first target reached after 0.5 s
        m.start_segment(1.0);
        sample(&mut m, 1.0, 0.5, 3.0);
        assert!(!m.finish().reached, "the second target is not reached yet");
        sample(&mut m, 3.0, 2.99, 3.0); // reached 2 s after it was set
        let s = m.finish();
        assert!(s.reached);
        assert_eq!(s.time_to_reach_s, Some(2.0));
        // A segment that was never reached spoils the trial even if later ones are.
        m.start_segment(4.0);
        sample(&mut m, 4.0, 2.99, 0.0);
        m.start_segment(5.0);
        sample(&mut m, 5.0, 2.99, 2.99);
        assert!(!m.finish().reached);
    }

    #[test]
    fn failed_trials_count_only_toward_the_success_rate() {
        let good = synthetic().finish();
        let mut bad = synthetic();
        bad.fail("Tipped");
        let mut bad = bad.finish();
        assert!(!bad.success && bad.failure_reason.as_deref() == Some("Tipped"));
        bad.ee_pos_err_m = 100.0;
        let mut other = good.clone();
        other.ee_pos_err_m = 0.05;
        let s = summarize(&[good.clone(), bad, other]);
        assert_eq!(s.trials, 3);
        assert!((s.success_rate - 2.0 / 3.0).abs() < 1e-15);
        assert!((s.ee_pos_err_m - (0.03 + 0.05) / 2.0).abs() < 1e-12);
        assert!((s.ee_pos_err_std_m - 0.01).abs() < 1e-12);
        assert_eq!(s.reached_rate, 1.0);
        assert!((s.time_to_reach_s - 0.2).abs() < 1e-12);
        // Solve times over every call of every trial (the failed one too): 3 x (4 calls, 250 us).
        assert!((s.qp_solve_mean_us.unwrap() - 250.0).abs() < 1e-9);
        assert_eq!(s.fallback_steps, 3);
    }

    #[test]
    fn a_trial_without_a_qp_reports_no_solve_times_and_an_empty_window_is_nan() {
        let mut m = TrialMetrics::new(10.0, vec![]);
        m.push(&StepSample {
            t_s: 0.0,
            tau_nm: &[],
            qdot: &[],
            world_from_ee: SE3::new(Matrix3::identity(), Vector3::zeros()),
            world_from_target: SE3::new(Matrix3::identity(), Vector3::zeros()),
            wheel_xy_base: &[],
        });
        m.record_control(None, false);
        let s = m.finish();
        assert_eq!(s.qp_solve_mean_us, None);
        assert!(s.ee_pos_err_m.is_nan());
    }
}
