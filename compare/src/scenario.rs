//! Scenarios: what every controller is put through, from TOML (embedded or a user file).
//!
//! A trial is the realisation of a scenario for `(base seed, trial index)`: its random draws
//! come from ChaCha8 seeded with the base seed on stream `trial`, so every controller sees the
//! identical targets for the same (scenario, seed, trial), on any machine and any `--jobs`.

use anyhow::{bail, Context, Result};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wqm_models::{spatial::exp3, ArmIk, Robot, SE3};

/// The embedded scenario files, by name.
pub const BUILTIN: [(&str, &str); 2] = [
    ("fixed_points", include_str!("../scenarios/fixed_points.toml")),
    ("spatial_circle", include_str!("../scenarios/spatial_circle.toml")),
];

/// A scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (for tables and CSV).
    pub name: String,
    /// One line saying what it tests.
    pub description: String,
    /// Duration of a trial, s.
    pub duration_s: f64,
    /// Reference speed `v` of `eps_ref = max(eps_0 - v t, 0)`, 1/s.
    pub eps_speed: f64,
    /// Tracking errors are averaged over the last `hold_window_s` of a trial, s.
    pub hold_window_s: f64,
    /// How targets are drawn.
    pub targets: Targets,
}

/// Plane of a circle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Plane {
    /// Horizontal.
    Xy,
    /// Vertical, across the robot.
    Yz,
    /// Vertical, along the robot.
    Xz,
}

/// Target generators.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Targets {
    /// A random reachable pose near the stand EE, held.
    FixedPoints {
        /// Half-widths of the offset box, m.
        box_m: [f64; 3],
        /// Largest rotation from the stand EE orientation, rad.
        max_angle_rad: f64,
    },
    /// A circle at fixed orientation.
    SpatialCircle {
        /// Radius, m.
        radius_m: f64,
        /// Period, s.
        period_s: f64,
        /// Centre relative to the stand EE, m.
        centre_offset_m: [f64; 3],
        /// Plane of the circle.
        plane: Plane,
    },
}

/// The realised targets of one trial.
#[derive(Clone, Debug, PartialEq)]
pub enum TrialTargets {
    /// One pose for the whole trial.
    Fixed(SE3),
    /// `centre + r (cos, sin)(2 pi t / period + phase)` in the plane, orientation fixed.
    Circle {
        /// Centre in the world.
        centre: Vector3<f64>,
        /// Radius, m.
        radius_m: f64,
        /// Period, s.
        period_s: f64,
        /// Phase at t = 0, rad.
        phase_rad: f64,
        /// Plane.
        plane: Plane,
        /// Orientation held.
        rotation: nalgebra::Matrix3<f64>,
    },
}

impl TrialTargets {
    /// The target at time `t_s`.
    pub fn at(&self, t_s: f64) -> SE3 {
        match self {
            TrialTargets::Fixed(p) => *p,
            TrialTargets::Circle { centre, radius_m, period_s, phase_rad, plane, rotation } => {
                let a = std::f64::consts::TAU * t_s / period_s + phase_rad;
                let (c, s) = (radius_m * a.cos(), radius_m * a.sin());
                let d = match plane {
                    Plane::Xy => Vector3::new(c, s, 0.0),
                    Plane::Yz => Vector3::new(0.0, c, s),
                    Plane::Xz => Vector3::new(c, 0.0, s),
                };
                SE3::new(*rotation, centre + d)
            }
        }
    }
}

impl Scenario {
    /// An embedded scenario by name, or a TOML file by path; errors name the valid choices.
    pub fn load(name_or_file: &str) -> Result<Self> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_file) {
            return Self::from_toml(text, name_or_file);
        }
        let path = std::path::Path::new(name_or_file);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scenario file {name_or_file}"))?;
            return Self::from_toml(&text, name_or_file);
        }
        bail!(
            "unknown scenario '{name_or_file}'; built-in scenarios: {} (or give a .toml file)",
            BUILTIN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
        )
    }

    /// A scenario from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let s: Self = toml::from_str(text).with_context(|| format!("scenario {origin}"))?;
        for (what, v) in [("duration_s", s.duration_s), ("eps_speed", s.eps_speed), ("hold_window_s", s.hold_window_s)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("scenario {origin}: {what} = {v}: expected a finite value > 0");
            }
        }
        if s.hold_window_s > s.duration_s {
            bail!("scenario {origin}: hold_window_s = {} exceeds duration_s = {}", s.hold_window_s, s.duration_s);
        }
        Ok(s)
    }

    /// The targets of trial `trial` for `base_seed`, around the EE pose `stand_ee` of the stand
    /// configuration with base placement `world_from_base`.
    pub fn realise(&self, robot: &Robot, world_from_base: &SE3, stand_ee: &SE3, base_seed: u64, trial: u64) -> Result<TrialTargets> {
        let mut rng = ChaCha8Rng::seed_from_u64(base_seed);
        rng.set_stream(trial);
        match &self.targets {
            Targets::FixedPoints { box_m, max_angle_rad } => {
                let ik = ArmIk::new(robot)?;
                let seed_q: Vec<f64> = robot.ids.arm.iter().map(|_| 0.0).collect();
                for _ in 0..200 {
                    let offset = Vector3::new(
                        rng.random_range(-box_m[0]..=box_m[0]),
                        rng.random_range(-box_m[1]..=box_m[1]),
                        rng.random_range(-box_m[2]..=box_m[2]),
                    );
                    let axis = Vector3::new(rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0));
                    let angle = rng.random_range(0.0..=*max_angle_rad);
                    let rot = if axis.norm() > 1e-9 { exp3(&(axis.normalize() * angle)) } else { nalgebra::Matrix3::identity() };
                    let target = SE3::new(rot * stand_ee.rotation, stand_ee.translation + offset);
                    // Reachable from the stand stance: the arm alone places the EE there.
                    if ik.solve(&world_from_base.inverse().compose(&target), &seed_q).is_ok() {
                        return Ok(TrialTargets::Fixed(target));
                    }
                }
                bail!("scenario {}: no reachable target found in 200 draws (box too large?)", self.name)
            }
            Targets::SpatialCircle { radius_m, period_s, centre_offset_m, plane } => Ok(TrialTargets::Circle {
                centre: stand_ee.translation + Vector3::from(*centre_offset_m),
                radius_m: *radius_m,
                period_s: *period_s,
                phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
                plane: *plane,
                rotation: stand_ee.rotation,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_scenario_parses_and_validates() {
        for (name, _) in BUILTIN {
            let s = Scenario::load(name).unwrap();
            assert_eq!(s.name, name);
        }
    }

    #[test]
    fn an_unknown_scenario_names_the_valid_ones() {
        let err = Scenario::load("fixed_point").unwrap_err().to_string();
        assert!(err.contains("fixed_points") && err.contains("spatial_circle"), "{err}");
    }

    #[test]
    fn a_misspelled_key_is_refused() {
        let text = include_str!("../scenarios/fixed_points.toml").replace("hold_window_s", "hold_window");
        let err = format!("{:#}", Scenario::from_toml(&text, "mine.toml").unwrap_err());
        assert!(err.contains("hold_window") && err.contains("mine.toml"), "{err}");
    }

    #[test]
    fn the_same_seed_and_trial_give_the_same_target_and_other_trials_differ() {
        let robot = Robot::wqm().unwrap();
        let q = robot.pose_q("stand").unwrap();
        let mut data = wqm_models::Data::new(&robot.model);
        wqm_models::forward_kinematics(&robot.model, &mut data, &q).unwrap();
        wqm_models::update_frame_placements(&robot.model, &mut data);
        let base = data.o_m_f[robot.ids.base_frame];
        let ee = data.o_m_f[robot.ids.ee_frame];
        let s = Scenario::load("fixed_points").unwrap();
        let a = s.realise(&robot, &base, &ee, 7, 3).unwrap();
        let b = s.realise(&robot, &base, &ee, 7, 3).unwrap();
        let c = s.realise(&robot, &base, &ee, 7, 4).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        let TrialTargets::Fixed(t) = a else { panic!("fixed") };
        let d = t.translation - ee.translation;
        assert!(d.x.abs() <= 0.15 && d.y.abs() <= 0.15 && d.z.abs() <= 0.1);
    }

    #[test]
    fn a_circle_target_moves_on_its_circle_at_its_period() {
        let c = TrialTargets::Circle {
            centre: Vector3::new(1.0, 0.0, 0.5),
            radius_m: 0.15,
            period_s: 5.0,
            phase_rad: 0.0,
            plane: Plane::Yz,
            rotation: nalgebra::Matrix3::identity(),
        };
        assert!((c.at(0.0).translation - Vector3::new(1.0, 0.15, 0.5)).norm() < 1e-12);
        assert!((c.at(1.25).translation - Vector3::new(1.0, 0.0, 0.65)).norm() < 1e-12);
        assert!((c.at(5.0).translation - c.at(0.0).translation).norm() < 1e-12);
    }
}
