//! The WBC expert acting through the policy's PD (the imitation labels executed as actions):
//! `cargo run --release -p wqm-train --example expert_check -- [DECIMATION] [EPISODES] [lookahead 0/1] [nominal 0/1]`
//! (environment: `KP_SCALE`, `KD_SCALE`, `REFERENCE=feedback`, `EXPERT=hqp`, `DIST_MAX`, `SPEED_MAX`,
//! `WBC=FILE.toml`: the expert's WBC settings, the defaults where it is silent; `ARM=ik`, `ARM_GAIN`,
//! `ARM_CLIP=m,rad`, `ARM_GAIN_ROT`: the arm's labels from differential IK; `WHEELS=stance` or `reference`,
//! `WHEEL_GAIN`, `WHEEL_SPEED`: the wheels' kinematic labels; `SKID_LABELS=1`: the sliding wheels'
//! labels from the expert's skid-steering speed references; `HEIGHT_MAX`: the highest target, m;
//! `WHEEL_BIAS`, `LEG_BIAS`: the standard deviation of a per-episode action offset of the wheels,
//! and of the legs and arm, in action units; `FAR`: the share of targets drawn at the far distances
//! of `loco_mani`, `EPISODE_S`: the episode length, s; `WHEEL_YAW`: the wheels' reference labels'
//! largest yaw rate, rad/s (default 0.5), `WHEEL_KD`: the wheels' velocity gain, N m s/rad
//! (default the contract's 0.6), `LEG_KD_SCALE`: the legs' damping factor in place of `KD_SCALE`,
//! `BEARING=lo,hi`: the targets' bearing range off the start heading, rad, `WHEEL_TORQUE_ABOVE_D`:
//! the wheels' torque labels above this D (`imitation.wheel_torque_above_d`),
//! `WHEEL_TORQUE_BEYOND_M`: beyond this distance of the target (`imitation.wheel_torque_beyond_m`);
//! `MAX_TILT`: the imitation's tilt limit, rad).
//! Each episode's line names the failure that ended it; the last lines count them.
use wqm_train::env::{Env, EnvSettings, Task};
use wqm_train::imitate::{Expert, ExpertKind};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dec: usize = args.get(1).map_or(Ok(10), |s| s.parse())?;
    let episodes: usize = args.get(2).map_or(Ok(8), |s| s.parse())?;
    let lookahead = args.get(3).is_none_or(|s| s == "1");
    let nominal = args.get(4).is_none_or(|s| s == "1");
    let robot = wqm_models::Robot::wqm()?;
    let mut c = wqm_train::trainer::actor_contract(&robot)?.config;
    c.decimation = dec;
    // Optional gain scales (KP_SCALE, KD_SCALE) to probe how the PD and the held labels interact.
    let scale = |name: &str| std::env::var(name).ok().and_then(|s| s.parse::<f64>().ok()).unwrap_or(1.0);
    let (kp_s, kd_s) = (scale("KP_SCALE"), scale("KD_SCALE"));
    let wheel = wqm_train::trainer::actor_contract(&robot)?.is_wheel;
    for k in (0..c.kp.len()).filter(|&k| !wheel[k]) {
        c.kp[k] *= kp_s;
        c.kd[k] *= kd_s;
    }
    // LEG_KD_SCALE: the legs' damping factor in place of KD_SCALE (the arm keeps KD_SCALE).
    if let Some(f) = std::env::var("LEG_KD_SCALE").ok().map(|s| s.parse::<f64>()).transpose()? {
        let base = wqm_train::trainer::actor_contract(&robot)?;
        for k in (0..c.kd.len()).filter(|&k| robot.ids.leg.contains(&base.joint_map[k])) {
            c.kd[k] = base.config.kd[k] * f;
        }
    }
    // WHEEL_KD: the wheels' velocity gain, N m s/rad (the contract's 0.6 by default).
    if let Some(kd) = std::env::var("WHEEL_KD").ok().map(|s| s.parse::<f64>()).transpose()? {
        for k in (0..c.kd.len()).filter(|&k| wheel[k]) {
            c.kd[k] = kd;
        }
    }
    let contract = wqm_policy::Contract::resolve(c, &robot).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut settings = if nominal { EnvSettings::nominal(Task::Reach) } else { EnvSettings::default() };
    // DIST_MAX, SPEED_MAX: the farthest target (m) and the fastest eps_ref speed (1/s) drawn.
    if let Some(d) = std::env::var("DIST_MAX").ok().and_then(|s| s.parse().ok()) {
        settings.target_distance_m[1] = d;
    }
    if let Some(h) = std::env::var("HEIGHT_MAX").ok().and_then(|s| s.parse().ok()) {
        settings.target_height_m[1] = h;
    }
    if let Some(v) = std::env::var("SPEED_MAX").ok().and_then(|s| s.parse().ok()) {
        settings.eps_speed[1] = v;
    }
    // FAR: `far_target_fraction`; EPISODE_S: `episode_s`.
    let env_number = |name: &str| std::env::var(name).ok().map(|s| s.parse::<f64>()).transpose();
    if let Some(f) = env_number("FAR")? {
        settings.far_target_fraction = f;
    }
    if let Some(t) = env_number("EPISODE_S")? {
        settings.episode_s = t;
    }
    // BEARING=lo,hi: the targets' bearing range off the start heading, rad (`target_bearing_rad`).
    if let Ok(b) = std::env::var("BEARING") {
        let v = b.split(',').map(|x| x.parse::<f64>()).collect::<Result<Vec<_>, _>>()?;
        anyhow::ensure!(v.len() == 2, "BEARING={b}: expected two numbers, lo,hi in rad");
        settings.target_bearing_rad = [v[0], v[1]];
    }
    let max_tilt = env_number("MAX_TILT")?.unwrap_or(std::f64::consts::PI);
    let mut env = Env::new(&robot, contract.clone(), settings, 7).map_err(anyhow::Error::msg)?;
    // REFERENCE=feedback: the trunk reference from the current state only (what a policy can
    // imitate); EXPERT=hqp: the hierarchical QP.
    let mut wbc = match std::env::var("WBC") {
        Ok(path) => wqm_wbc::WbcSettings::from_toml_file(&path).map_err(|e| anyhow::anyhow!("{path}: {e}"))?,
        Err(_) => wqm_wbc::WbcSettings::default(),
    };
    if std::env::var("REFERENCE").is_ok_and(|r| r == "feedback") {
        wbc.drive.reference = wqm_wbc::TrunkReference::Feedback;
    }
    let kind = if std::env::var("EXPERT").is_ok_and(|e| e == "hqp") { ExpertKind::Hqp } else { ExpertKind::Wqp };
    let mut expert = Expert::new(&robot, kind, wbc, lookahead)?;
    // ARM=ik: the arm's labels from differential IK (`imitation.arm_labels = "ik"`), ARM_GAIN its gain.
    if std::env::var("ARM").is_ok_and(|a| a == "ik") {
        let clip = std::env::var("ARM_CLIP").ok().map(|c| c.split(',').map(|x| x.parse::<f64>()).collect::<Result<Vec<_>, _>>());
        let clip = match clip {
            Some(Ok(c)) if c.len() == 2 => Some([c[0], c[1]]),
            Some(_) => anyhow::bail!("ARM_CLIP: expected two numbers, m,rad"),
            None => None,
        };
        // ARM_GAIN_ROT: the rotation error's own gain (`imitation.arm_ik_gain_rot`).
        let gain_rot = std::env::var("ARM_GAIN_ROT").ok().map(|s| s.parse::<f64>()).transpose()?;
        expert = expert.with_arm_ik_gains(&robot, &contract, scale("ARM_GAIN"), gain_rot, clip)?;
    }
    // WHEELS=stance: the wheels' labels toward the target's stance (`imitation.wheel_labels =
    // "stance"`), WHEEL_GAIN its gain (1/s) and WHEEL_SPEED its largest speed (m/s, default 0.5);
    // WHEELS=reference: along the expert's own trunk reference (yaw rate at most 0.5 rad/s).
    let speed = std::env::var("WHEEL_SPEED").ok().map_or(Ok(0.5), |s| s.parse::<f64>())?;
    match std::env::var("WHEELS").as_deref() {
        Ok("stance") => expert = expert.with_wheel_stance(&robot, &contract, scale("WHEEL_GAIN"), speed)?,
        Ok("reference") => {
            expert = expert.with_wheel_reference(&robot, &contract, speed, env_number("WHEEL_YAW")?.unwrap_or(0.5))?.with_wheel_torque_above_d(env_number("WHEEL_TORQUE_ABOVE_D")?).with_wheel_torque_beyond_m(env_number("WHEEL_TORQUE_BEYOND_M")?)
        }
        Ok(other) => anyhow::bail!("WHEELS={other}: expected stance or reference"),
        Err(_) => {}
    }
    // SKID_LABELS=1: while the expert skid-steers, the sliding wheels' labels from its wheel
    // speed references (`imitation.wheel_skid_labels`).
    if std::env::var("SKID_LABELS").is_ok_and(|s| s == "1") {
        expert = expert.with_skid_wheel_labels(&robot, &contract)?;
    }
    // WHEEL_BIAS, LEG_BIAS: the standard deviation of a per-episode offset added to every
    // wheel's (leg's and arm's) action and held through the episode, in action units: the
    // expert's tolerance of a fitted policy's systematic error.
    let bias_sd = |name: &str| std::env::var(name).ok().map_or(Ok(0.0), |s| s.parse::<f64>());
    let (wheel_sd, leg_sd) = (bias_sd("WHEEL_BIAS")?, bias_sd("LEG_BIAS")?);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(11);
    let draw = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
        use rand::Rng;
        (0..contract.joint_map.len())
            .map(|k| {
                // Box-Muller: a standard normal from two uniforms.
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
                let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                (z * if contract.is_wheel[k] { wheel_sd } else { leg_sd }) as f32
            })
            .collect()
    };
    let mut bias = draw(&mut rng);
    expert.reset(&env);
    let period = dec as f64 * 0.002;
    let mut a = vec![0.0f32; contract.joint_map.len()];
    let mut done = 0;
    let mut fails = 0;
    let mut successes = 0;
    // The EE error one step before each episode that was not a failure ended (m, rad).
    let mut end_errors = Vec::new();
    let mut reasons = std::collections::BTreeMap::new();
    while done < episodes {
        let target = env.target();
        let (d_p, d_theta) = env.ee_error();
        let ok = expert.label(&env, &contract, period, &mut a);
        for (x, b) in a.iter_mut().zip(&bias) {
            *x += b;
        }
        let mut out = env.step(&a).map_err(anyhow::Error::msg)?;
        // The imitation's tilt limit ends the episode as a failure (`imitation.max_tilt_rad`).
        let mut tilted = false;
        if out.episode.is_none() && env.trunk_tilt_rad() > max_tilt {
            out.episode = Some(env.abort_episode().map_err(anyhow::Error::msg)?);
            tilted = true;
        }
        if !ok {
            eprint!("!");
        }
        if let Some(e) = out.episode {
            done += 1;
            fails += usize::from(e.failed);
            successes += usize::from(e.success);
            if !e.failed {
                end_errors.push((d_p, d_theta));
            }
            let reason = match (e.failure, tilted) {
                (Some(f), _) => format!("{f:?}"),
                (None, true) => "TiltLimit".to_string(),
                (None, false) if e.failed => "NonFinite".to_string(),
                (None, false) => "-".to_string(),
            };
            println!(
                "episode {done}: failed {} ({reason}) success {} length {} target ({:.2}, {:.2}, {:.2}) end error {d_p:.3} m {d_theta:.3} rad",
                e.failed, e.success, e.length, target.translation.x, target.translation.y, target.translation.z
            );
            *reasons.entry(reason).or_insert(0usize) += 1;
            expert.reset(&env);
            bias = draw(&mut rng);
        }
    }
    println!("decimation {dec}: {fails}/{episodes} failed, {successes}/{episodes} at the target");
    println!("how the episodes ended: {reasons:?}");
    let n = end_errors.len().max(1) as f64;
    let (p, r) = end_errors.iter().fold((0.0, 0.0), |(p, r), (a, b)| (p + a, r + b));
    println!("mean end error of the {} episodes not failed: {:.3} m {:.3} rad", end_errors.len(), p / n, r / n);
    Ok(())
}
