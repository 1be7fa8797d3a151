//! Scenarios: what every controller is put through, from TOML (embedded or a user file).
//!
//! A trial is the realisation of a scenario for `(base seed, trial index)`: its random draws
//! come from ChaCha8 seeded with the base seed on stream `trial`, so every controller sees the
//! identical targets for the same (scenario, seed, trial), on any machine and any `--jobs`.

use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wqm_models::{spatial::exp3, ArmIk, Robot, SE3};
use wqm_sim::{Push, Terrain};

/// The embedded scenario files, by name.
pub const BUILTIN: [(&str, &str); 6] = [
    (
        "fixed_points",
        include_str!("../scenarios/fixed_points.toml"),
    ),
    (
        "spatial_circle",
        include_str!("../scenarios/spatial_circle.toml"),
    ),
    (
        "random_around",
        include_str!("../scenarios/random_around.toml"),
    ),
    ("loco_mani", include_str!("../scenarios/loco_mani.toml")),
    (
        "rough_terrain",
        include_str!("../scenarios/rough_terrain.toml"),
    ),
    ("disturbed", include_str!("../scenarios/disturbed.toml")),
];

/// A scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (for tables and CSV).
    pub name: String,
    /// One line saying what it tests.
    pub description: String,
    /// Trials run when the command line does not say.
    pub trials: usize,
    /// Duration of a trial, s.
    pub duration_s: f64,
    /// Reference speed `v` of `eps_ref = max(eps_0 - v t, 0)`, 1/s.
    pub eps_speed: f64,
    /// Tracking errors are averaged over the last `hold_window_s` of a trial, s.
    pub hold_window_s: f64,
    /// When set, a trial whose reference arrives late is lengthened: it lasts
    /// `max(duration_s, eps_0 / eps_speed + settle_s + hold_window_s)`, so that its hold window
    /// never starts before `settle_s` after `eps_ref` reached zero (without it, a far target's
    /// errors would be those of a reference still on its way). Held targets only
    /// (`fixed_points`, `random_around`); unset (the default), every trial lasts `duration_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_s: Option<f64>,
    /// How targets are drawn.
    pub targets: Targets,
    /// The ground (default flat).
    #[serde(default)]
    pub terrain: TerrainSpec,
    /// Pushes, payload, friction and sensor noise (default none).
    #[serde(default)]
    pub disturbances: Disturbances,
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
    /// One target anywhere around the robot (behind it too), held: the seed's ablation protocol.
    RandomAround {
        /// Range of the horizontal distance from the base, m.
        distance_m: [f64; 2],
        /// Range of the height above the ground, m.
        height_m: [f64; 2],
        /// Largest rotation from the stand EE orientation turned toward the target, rad.
        max_angle_rad: f64,
    },
    /// The seed's loco-mani cycle: a target far away in any direction, reached by driving, then
    /// moved far again, `targets` times, each held for `segment_s`.
    LocoMani {
        /// Range of the horizontal distance of each target from the previous one (the first:
        /// from the base), m.
        distance_m: [f64; 2],
        /// Range of the height above the ground, m.
        height_m: [f64; 2],
        /// Largest rotation from the stand EE orientation turned toward the target, rad.
        max_angle_rad: f64,
        /// Number of targets.
        targets: usize,
        /// Time each target is held, s (`duration_s` must be `targets x segment_s`).
        segment_s: f64,
    },
}

/// The ground of a scenario; random terrain gets its seed from the trial.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TerrainSpec {
    /// Flat ground at z = 0.
    #[default]
    Flat,
    /// Rough height field (see `wqm_sim::Terrain::Rough`), new heights every trial.
    Rough {
        /// Peak height deviation, m.
        amplitude_m: f64,
        /// Grid spacing, m (default 0.1).
        #[serde(default = "default_resolution")]
        resolution_m: f64,
    },
}

fn default_resolution() -> f64 {
    0.1
}

/// Sensor noise on what the controllers measure (not on what the metrics see): uniform in
/// `[-a, a]`, drawn anew each physics step, identical for every controller of a trial.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorNoise {
    /// Joint positions, rad.
    pub joint_pos_rad: f64,
    /// Joint velocities, rad/s.
    pub joint_vel_rad_s: f64,
    /// Base linear velocity (base frame), m/s.
    pub base_lin_vel_m_s: f64,
    /// Base angular velocity (base frame), rad/s.
    pub base_ang_vel_rad_s: f64,
}

impl SensorNoise {
    /// Whether any amplitude is set.
    pub fn is_active(&self) -> bool {
        [
            self.joint_pos_rad,
            self.joint_vel_rad_s,
            self.base_lin_vel_m_s,
            self.base_ang_vel_rad_s,
        ]
        .iter()
        .any(|a| *a > 0.0)
    }
}

/// Disturbances of a scenario, drawn per trial. Ranges are `[low, high]`, uniform.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Disturbances {
    /// Pushes on the trunk per trial.
    pub pushes: usize,
    /// Range of the horizontal push force, N (direction uniform).
    pub push_force_n: [f64; 2],
    /// Duration of each push, s.
    pub push_duration_s: f64,
    /// Window in which pushes start, s.
    pub push_window_s: [f64; 2],
    /// Range of the payload at the EE, kg (attached from the start).
    pub payload_kg: [f64; 2],
    /// Range of the ground friction factor (`[1, 1]` or unset: unchanged).
    pub friction_factor: Option<[f64; 2]>,
    /// Sensor noise.
    pub noise: SensorNoise,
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
        rotation: Matrix3<f64>,
    },
    /// Poses that take over at their start times (the first at 0), s.
    Sequence(Vec<(f64, SE3)>),
}

impl TrialTargets {
    /// The target at time `t_s`.
    pub fn at(&self, t_s: f64) -> SE3 {
        match self {
            TrialTargets::Fixed(p) => *p,
            TrialTargets::Circle {
                centre,
                radius_m,
                period_s,
                phase_rad,
                plane,
                rotation,
            } => {
                let a = std::f64::consts::TAU * t_s / period_s + phase_rad;
                let (c, s) = (radius_m * a.cos(), radius_m * a.sin());
                let d = match plane {
                    Plane::Xy => Vector3::new(c, s, 0.0),
                    Plane::Yz => Vector3::new(0.0, c, s),
                    Plane::Xz => Vector3::new(c, 0.0, s),
                };
                SE3::new(*rotation, centre + d)
            }
            TrialTargets::Sequence(list) => list[self.segment(t_s)].1,
        }
    }

    /// Index of the target active at `t_s` (0 unless the trial moves its target).
    pub fn segment(&self, t_s: f64) -> usize {
        match self {
            TrialTargets::Sequence(list) => list
                .iter()
                .rposition(|(start, _)| *start <= t_s)
                .unwrap_or(0),
            _ => 0,
        }
    }
}

/// Everything one trial needs, identical for every controller of the same (scenario, seed, trial).
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// Trial index.
    pub trial: u64,
    /// Base seed of the run.
    pub seed: u64,
    /// The targets.
    pub targets: TrialTargets,
    /// The ground.
    pub terrain: Terrain,
    /// Pushes on the trunk.
    pub pushes: Vec<Push>,
    /// Payload at the EE, kg.
    pub payload_kg: f64,
    /// Ground friction factor (1: the simulator's default).
    pub friction_factor: f64,
    /// Sensor noise and the seed of its draws.
    pub noise: SensorNoise,
    /// Seed of the sensor noise (ChaCha8).
    pub noise_seed: u64,
}

/// Draws uniformly from `[lo, hi]`; always one draw, also for a degenerate range, so that the
/// draws after it stay aligned whatever the ranges.
fn uniform(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    let u: f64 = rng.random_range(0.0..1.0);
    r[0] + (r[1] - r[0]) * u
}

fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Matrix3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..=1.0),
        rng.random_range(-1.0..=1.0),
        rng.random_range(-1.0..=1.0),
    );
    let angle = max_angle * rng.random_range(0.0..=1.0);
    if axis.norm() > 1e-9 {
        exp3(&(axis.normalize() * angle))
    } else {
        Matrix3::identity()
    }
}

fn rot_z(yaw: f64) -> Matrix3<f64> {
    exp3(&Vector3::new(0.0, 0.0, yaw))
}

/// Stance distances (horizontal, base to target) tried by the reachability check, m.
const STANCE_DISTANCES_M: [f64; 6] = [0.2, 0.35, 0.5, 0.65, 0.8, 0.95];

/// Whether the arm reaches `target` from the stand stance or from a stance on the line to it,
/// facing it (the base at stand height and attitude, turned toward the target).
fn reachable(ik: &ArmIk, seed_q: &[f64], stand_base: &SE3, target: &SE3) -> bool {
    if ik
        .solve(&stand_base.inverse().compose(target), seed_q)
        .is_ok()
    {
        return true;
    }
    let d = target.translation - stand_base.translation;
    let bearing = d.y.atan2(d.x);
    let dir = Vector3::new(bearing.cos(), bearing.sin(), 0.0);
    STANCE_DISTANCES_M.iter().any(|dist| {
        let p = Vector3::new(
            target.translation.x,
            target.translation.y,
            stand_base.translation.z,
        ) - dir * *dist;
        let base = SE3::new(rot_z(bearing) * stand_base.rotation, p);
        ik.solve(&base.inverse().compose(target), seed_q).is_ok()
    })
}

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// Draws of candidate targets before a realisation gives up.
const MAX_DRAWS: usize = 200;

impl Scenario {
    /// An embedded scenario by name, or a TOML file by path; errors name the valid choices.
    pub fn load(name_or_file: &str) -> Result<Self> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_file) {
            return Self::from_toml(text, name_or_file);
        }
        let path = std::path::Path::new(name_or_file);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read scenario file {name_or_file}"))?;
            return Self::from_toml(&text, name_or_file);
        }
        bail!(
            "unknown scenario '{name_or_file}'; built-in scenarios: {} (or give a .toml file)",
            BUILTIN
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        )
    }

    /// Length of a trial whose reference starts at `eps_0`, s: `duration_s`, or longer when
    /// `settle_s` is set and the reference arrives too late for it.
    pub fn trial_duration_s(&self, eps_0: f64) -> f64 {
        match self.settle_s {
            Some(settle) if eps_0.is_finite() => self
                .duration_s
                .max(eps_0 / self.eps_speed + settle + self.hold_window_s),
            _ => self.duration_s,
        }
    }

    /// The embedded TOML text of a built-in scenario.
    pub fn builtin_text(name: &str) -> Option<&'static str> {
        BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
    }

    /// A scenario from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let s: Self = toml::from_str(text).with_context(|| format!("scenario {origin}"))?;
        s.validate().with_context(|| format!("scenario {origin}"))?;
        Ok(s)
    }

    fn validate(&self) -> Result<()> {
        for (what, v) in [
            ("duration_s", self.duration_s),
            ("eps_speed", self.eps_speed),
            ("hold_window_s", self.hold_window_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{what} = {v}: expected a finite value > 0");
            }
        }
        if self.hold_window_s > self.duration_s {
            bail!(
                "hold_window_s = {} exceeds duration_s = {}",
                self.hold_window_s,
                self.duration_s
            );
        }
        if self.trials == 0 {
            bail!("trials = 0: expected at least 1");
        }
        if let Some(settle) = self.settle_s {
            if !non_negative(settle) {
                bail!("settle_s = {settle}: expected a finite value >= 0");
            }
            if !matches!(
                self.targets,
                Targets::FixedPoints { .. } | Targets::RandomAround { .. }
            ) {
                bail!(
                    "settle_s is set, but targets.kind is not fixed_points or random_around: \
                     only a held target lengthens its trial (remove settle_s)"
                );
            }
        }
        let range = |what: &str, r: [f64; 2], min: f64| -> Result<()> {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] >= min && r[1] >= r[0]) {
                bail!("{what} = {r:?}: expected [low, high] with {min} <= low <= high");
            }
            Ok(())
        };
        match &self.targets {
            Targets::FixedPoints {
                box_m,
                max_angle_rad,
            } => {
                if !box_m.iter().all(|b| non_negative(*b)) || !non_negative(*max_angle_rad) {
                    bail!("targets: box_m and max_angle_rad must be finite and non-negative");
                }
            }
            Targets::SpatialCircle {
                radius_m, period_s, ..
            } => {
                if !(*radius_m > 0.0 && *period_s > 0.0) {
                    bail!("targets: radius_m and period_s must be > 0");
                }
            }
            Targets::RandomAround {
                distance_m,
                height_m,
                ..
            } => {
                range("targets.distance_m", *distance_m, 0.0)?;
                range("targets.height_m", *height_m, 0.0)?;
            }
            Targets::LocoMani {
                distance_m,
                height_m,
                targets,
                segment_s,
                ..
            } => {
                range("targets.distance_m", *distance_m, 0.0)?;
                range("targets.height_m", *height_m, 0.0)?;
                if *targets == 0 || !positive(*segment_s) {
                    bail!("targets: targets must be >= 1 and segment_s > 0");
                }
                if (*targets as f64 * segment_s - self.duration_s).abs() > 1e-9 {
                    bail!(
                        "duration_s = {} must equal targets x segment_s = {}",
                        self.duration_s,
                        *targets as f64 * segment_s
                    );
                }
            }
        }
        if let TerrainSpec::Rough {
            amplitude_m,
            resolution_m,
        } = &self.terrain
        {
            if !(*amplitude_m >= 0.0 && *resolution_m > 0.0) {
                bail!("terrain: amplitude_m must be >= 0 and resolution_m > 0");
            }
        }
        let d = &self.disturbances;
        if d.pushes > 0 {
            range("disturbances.push_force_n", d.push_force_n, 0.0)?;
            range("disturbances.push_window_s", d.push_window_s, 0.0)?;
            if !positive(d.push_duration_s) {
                bail!("disturbances.push_duration_s must be > 0 when pushes > 0");
            }
        }
        range("disturbances.payload_kg", d.payload_kg, 0.0)?;
        if let Some(f) = d.friction_factor {
            range("disturbances.friction_factor", f, 0.0)?;
        }
        let n = &d.noise;
        if [
            n.joint_pos_rad,
            n.joint_vel_rad_s,
            n.base_lin_vel_m_s,
            n.base_ang_vel_rad_s,
        ]
        .iter()
        .any(|a| !(a.is_finite() && *a >= 0.0))
        {
            bail!("disturbances.noise: amplitudes must be finite and non-negative");
        }
        Ok(())
    }

    /// Trial `trial` for `base_seed`, around the EE pose `stand_ee` of the stand configuration
    /// with base placement `world_from_base`. Draws come in a fixed order (targets, terrain,
    /// disturbances), so adding a disturbance never changes the targets.
    pub fn realise(
        &self,
        robot: &Robot,
        world_from_base: &SE3,
        stand_ee: &SE3,
        base_seed: u64,
        trial: u64,
    ) -> Result<Trial> {
        let mut rng = ChaCha8Rng::seed_from_u64(base_seed);
        rng.set_stream(trial);
        let targets = self.realise_targets(&mut rng, robot, world_from_base, stand_ee)?;
        let terrain_seed: u64 = rng.random();
        let terrain = match &self.terrain {
            TerrainSpec::Flat => Terrain::Flat,
            TerrainSpec::Rough {
                amplitude_m,
                resolution_m,
            } => Terrain::Rough {
                amplitude_m: *amplitude_m,
                seed: terrain_seed,
                size_m: 20.0,
                resolution_m: *resolution_m,
            },
        };
        let d = &self.disturbances;
        let mut pushes = Vec::with_capacity(d.pushes);
        for _ in 0..d.pushes {
            let force = uniform(&mut rng, d.push_force_n);
            let heading = rng.random_range(0.0..std::f64::consts::TAU);
            let start = uniform(&mut rng, d.push_window_s);
            pushes.push(Push {
                start_s: start,
                duration_s: d.push_duration_s,
                force_n: [force * heading.cos(), force * heading.sin(), 0.0],
                torque_nm: [0.0; 3],
            });
        }
        let payload_kg = uniform(&mut rng, d.payload_kg);
        let friction_factor = uniform(&mut rng, d.friction_factor.unwrap_or([1.0, 1.0]));
        let noise_seed: u64 = rng.random();
        Ok(Trial {
            trial,
            seed: base_seed,
            targets,
            terrain,
            pushes,
            payload_kg,
            friction_factor,
            noise: d.noise.clone(),
            noise_seed,
        })
    }

    fn realise_targets(
        &self,
        rng: &mut ChaCha8Rng,
        robot: &Robot,
        world_from_base: &SE3,
        stand_ee: &SE3,
    ) -> Result<TrialTargets> {
        let ik = ArmIk::new(robot)?;
        let seed_q: Vec<f64> = robot.ids.arm.iter().map(|_| 0.0).collect();
        // The stand EE orientation turned about z by `yaw`: "looking" toward a bearing.
        let around = |rng: &mut ChaCha8Rng,
                      from: Vector3<f64>,
                      distance_m: [f64; 2],
                      height_m: [f64; 2],
                      max_angle: f64| {
            let bearing = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let dist = uniform(rng, distance_m);
            let z = uniform(rng, height_m);
            let rot = random_rotation(rng, max_angle) * rot_z(bearing) * stand_ee.rotation;
            SE3::new(
                rot,
                Vector3::new(
                    from.x + dist * bearing.cos(),
                    from.y + dist * bearing.sin(),
                    z,
                ),
            )
        };
        match &self.targets {
            Targets::FixedPoints {
                box_m,
                max_angle_rad,
            } => {
                for _ in 0..MAX_DRAWS {
                    let offset = Vector3::new(
                        rng.random_range(-box_m[0]..=box_m[0]),
                        rng.random_range(-box_m[1]..=box_m[1]),
                        rng.random_range(-box_m[2]..=box_m[2]),
                    );
                    let rot = random_rotation(rng, *max_angle_rad);
                    let target = SE3::new(rot * stand_ee.rotation, stand_ee.translation + offset);
                    // Reachable from the stand stance: the arm alone places the EE there.
                    if ik
                        .solve(&world_from_base.inverse().compose(&target), &seed_q)
                        .is_ok()
                    {
                        return Ok(TrialTargets::Fixed(target));
                    }
                }
                bail!(
                    "scenario {}: no reachable target found in {MAX_DRAWS} draws (box too large?)",
                    self.name
                )
            }
            Targets::SpatialCircle {
                radius_m,
                period_s,
                centre_offset_m,
                plane,
            } => Ok(TrialTargets::Circle {
                centre: stand_ee.translation + Vector3::from(*centre_offset_m),
                radius_m: *radius_m,
                period_s: *period_s,
                phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
                plane: *plane,
                rotation: stand_ee.rotation,
            }),
            Targets::RandomAround {
                distance_m,
                height_m,
                max_angle_rad,
            } => {
                for _ in 0..MAX_DRAWS {
                    let target = around(
                        rng,
                        world_from_base.translation,
                        *distance_m,
                        *height_m,
                        *max_angle_rad,
                    );
                    if reachable(&ik, &seed_q, world_from_base, &target) {
                        return Ok(TrialTargets::Fixed(target));
                    }
                }
                bail!("scenario {}: no reachable target found in {MAX_DRAWS} draws (ranges too wide?)", self.name)
            }
            Targets::LocoMani {
                distance_m,
                height_m,
                max_angle_rad,
                targets,
                segment_s,
            } => {
                let mut list = Vec::with_capacity(*targets);
                let mut from = world_from_base.translation;
                for k in 0..*targets {
                    let target = (0..MAX_DRAWS)
                        .map(|_| around(rng, from, *distance_m, *height_m, *max_angle_rad))
                        .find(|t| reachable(&ik, &seed_q, world_from_base, t));
                    let Some(target) = target else {
                        bail!("scenario {}: no reachable target found in {MAX_DRAWS} draws (ranges too wide?)", self.name)
                    };
                    from = target.translation;
                    list.push((k as f64 * segment_s, target));
                }
                Ok(TrialTargets::Sequence(list))
            }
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
        assert!(
            err.contains("fixed_points") && err.contains("spatial_circle"),
            "{err}"
        );
    }

    #[test]
    fn a_misspelled_key_is_refused() {
        let text =
            include_str!("../scenarios/fixed_points.toml").replace("hold_window_s", "hold_window");
        let err = format!("{:#}", Scenario::from_toml(&text, "mine.toml").unwrap_err());
        assert!(
            err.contains("hold_window") && err.contains("mine.toml"),
            "{err}"
        );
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
        assert_ne!(a.targets, c.targets);
        let TrialTargets::Fixed(t) = a.targets else {
            panic!("fixed")
        };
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
            rotation: Matrix3::identity(),
        };
        assert!((c.at(0.0).translation - Vector3::new(1.0, 0.15, 0.5)).norm() < 1e-12);
        assert!((c.at(1.25).translation - Vector3::new(1.0, 0.0, 0.65)).norm() < 1e-12);
        assert!((c.at(5.0).translation - c.at(0.0).translation).norm() < 1e-12);
    }

    fn stand() -> (Robot, SE3, SE3) {
        let robot = Robot::wqm().unwrap();
        let q = robot.pose_q("stand").unwrap();
        let mut data = wqm_models::Data::new(&robot.model);
        wqm_models::forward_kinematics(&robot.model, &mut data, &q).unwrap();
        wqm_models::update_frame_placements(&robot.model, &mut data);
        let (base, ee) = (
            data.o_m_f[robot.ids.base_frame],
            data.o_m_f[robot.ids.ee_frame],
        );
        (robot, base, ee)
    }

    #[test]
    fn random_around_targets_lie_in_their_ranges_all_around_the_robot() {
        let (robot, base, ee) = stand();
        let s = Scenario::load("random_around").unwrap();
        let mut behind = 0;
        for trial in 0..40 {
            let TrialTargets::Fixed(t) = s.realise(&robot, &base, &ee, 3, trial).unwrap().targets
            else {
                panic!("fixed")
            };
            let d = t.translation - base.translation;
            let horizontal = (d.x * d.x + d.y * d.y).sqrt();
            assert!(
                (0.3..=1.5).contains(&horizontal) && (0.2..=0.9).contains(&t.translation.z),
                "{:?}",
                t.translation
            );
            behind += usize::from(d.x < 0.0);
        }
        assert!(behind > 5, "targets behind the robot too ({behind} of 40)");
    }

    #[test]
    fn loco_mani_moves_its_target_far_at_each_segment() {
        let (robot, base, ee) = stand();
        let s = Scenario::load("loco_mani").unwrap();
        let trial = s.realise(&robot, &base, &ee, 0, 5).unwrap();
        let TrialTargets::Sequence(list) = &trial.targets else {
            panic!("sequence")
        };
        assert_eq!(list.len(), 2);
        assert_eq!((list[0].0, list[1].0), (0.0, 15.0));
        let mut from = base.translation;
        for (_, t) in list {
            let d = t.translation - from;
            let horizontal = (d.x * d.x + d.y * d.y).sqrt();
            assert!((2.0..=5.0).contains(&horizontal), "{horizontal}");
            from = t.translation;
        }
        assert_eq!(trial.targets.segment(14.99), 0);
        assert_eq!(trial.targets.segment(15.0), 1);
        assert_eq!(trial.targets.at(20.0), list[1].1);
    }

    #[test]
    fn terrain_and_disturbances_are_drawn_per_trial_after_the_targets() {
        let (robot, base, ee) = stand();
        let rough = Scenario::load("rough_terrain").unwrap();
        let plain = Scenario::load("random_around").unwrap();
        let (a, b) = (
            rough.realise(&robot, &base, &ee, 1, 0).unwrap(),
            rough.realise(&robot, &base, &ee, 1, 1).unwrap(),
        );
        assert!(matches!(a.terrain, Terrain::Rough { amplitude_m, .. } if amplitude_m == 0.03));
        assert_ne!(a.terrain, b.terrain, "each trial has its own heights");
        // Same draws for the targets: the terrain does not change them.
        assert_eq!(
            a.targets,
            plain.realise(&robot, &base, &ee, 1, 0).unwrap().targets
        );

        let d = Scenario::load("disturbed").unwrap();
        let f = Scenario::load("fixed_points").unwrap();
        let t = d.realise(&robot, &base, &ee, 2, 4).unwrap();
        assert_eq!(t, d.realise(&robot, &base, &ee, 2, 4).unwrap());
        assert_eq!(
            t.targets,
            f.realise(&robot, &base, &ee, 2, 4).unwrap().targets
        );
        assert_eq!(t.pushes.len(), 2);
        for p in &t.pushes {
            let force = (p.force_n[0].powi(2) + p.force_n[1].powi(2)).sqrt();
            assert!(
                (30.0..=80.0).contains(&force)
                    && (2.0..=6.0).contains(&p.start_s)
                    && p.force_n[2] == 0.0
            );
        }
        assert!((0.0..=1.0).contains(&t.payload_kg) && (0.6..=1.0).contains(&t.friction_factor));
        assert!(t.noise.is_active());
    }

    #[test]
    fn settle_s_lengthens_a_trial_whose_reference_arrives_late_and_only_held_targets_take_it() {
        let s = Scenario::load("random_around").unwrap();
        assert_eq!(s.settle_s, Some(1.0));
        // eps_0 = 2: the reference arrives at 4 s, the hold window (2 s) after 1 s more fits in 8 s.
        assert_eq!(s.trial_duration_s(2.0), 8.0);
        // eps_0 = 6: it arrives at 12 s; the trial lasts 12 + 1 + 2 s.
        assert!((s.trial_duration_s(6.0) - 15.0).abs() < 1e-12);
        assert_eq!(s.trial_duration_s(f64::NAN), 8.0);
        let plain = Scenario::load("fixed_points").unwrap();
        assert_eq!(plain.settle_s, None);
        assert_eq!(plain.trial_duration_s(6.0), plain.duration_s);

        let text = include_str!("../scenarios/random_around.toml");
        let bad = text.replace("settle_s = 1.0", "settle_s = -1.0");
        let err = format!("{:#}", Scenario::from_toml(&bad, "mine.toml").unwrap_err());
        assert!(err.contains("settle_s = -1") && err.contains(">= 0"), "{err}");
        let moving = include_str!("../scenarios/loco_mani.toml")
            .replace("[targets]", "settle_s = 1.0\n\n[targets]");
        let err = format!("{:#}", Scenario::from_toml(&moving, "mine.toml").unwrap_err());
        assert!(
            err.contains("settle_s is set") && err.contains("fixed_points or random_around"),
            "{err}"
        );
    }

    #[test]
    fn a_loco_mani_duration_must_match_its_segments() {
        let text = include_str!("../scenarios/loco_mani.toml")
            .replace("duration_s = 30.0", "duration_s = 20.0");
        let err = format!("{:#}", Scenario::from_toml(&text, "mine.toml").unwrap_err());
        assert!(err.contains("targets x segment_s"), "{err}");
    }
}
