//! The Reward Fusion Module against hand-computed values of the seed's equations (Section IV).

use wqm_policy::rfm::*;

const EPS: f64 = 1e-12;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= EPS * (1.0 + b.abs())
}

#[test]
fn every_equation_matches_a_hand_computed_value() {
    assert!(close(r_ep(0.25, 0.25), (-1.0f64).exp()));
    assert!(close(r_eo(0.0, 0.5), 1.0));
    assert!(close(r_eo(0.5, 0.5), 0.36787944117144233));
    assert!(close(micro_enhance(0.5, 2.0), 0.75));
    assert!(close(micro_enhance(0.5, 3.0), 0.625));
    // reg + reg (r_ep* + r_ep r_eo*) = 0.8 + 0.8 (1.2 + 0.6 x 1.5)
    assert!(close(prioritise(0.8, 1.2, 0.6, 1.5), 2.48));
    // a1 ||log||_F + a2 d_p with ||log||_F = sqrt(2) x 0.1 rad and a1 = 1/sqrt(2): 0.1 + 2 x 0.05
    assert!(close(se3_distance(std::f64::consts::SQRT_2 * 0.1, 0.05, std::f64::consts::FRAC_1_SQRT_2, 2.0), 0.2));
    assert!(close(cumulative_error(1.0, 0.25, 2.0, 20.0), 1.5));
    assert!(close(cumulative_error(19.5, 0.5, 2.0, 20.0), 20.0), "clipped at 20");
    assert!(close(r_cb(25.0, 20.0), 20.0) && close(r_cb(3.0, 20.0), 3.0));
    // |1.0 - 0.5| - 0.3 = 0.2 -> exp(-0.2 / 0.5); inside the release: 1
    assert!(close(r_dw(1.0, 0.5, 0.3, 0.5), (-0.4f64).exp()));
    assert!(close(r_dw(1.0, 0.9, 0.3, 0.5), 1.0));
    assert!(close(r_dw(0.0, 0.5, 0.3, 0.5), (-0.4f64).exp()), "symmetric: ahead of or behind the reference");
    // 0.99 x (-0.4) - (-0.5)
    assert!(close(r_pb(0.5, 0.4, 0.99), 0.104));
    // 0.5 + 0.5 (1.2 + 0.6 x 1.5) + 0.1 - 3 + 1
    assert!(close(r_mani(0.5, 1.2, 0.6, 1.5, 0.1, 3.0, 1.0), -0.35));
    // 0.5 + 0.5 x 0.8 - 0.15 x 2
    assert!(close(r_loco(0.5, 0.8, 0.15, 2.0), 0.6));
    // 0.75 x 2 + 0.25 x 4 - 1
    assert!(close(fuse(0.25, 2.0, 4.0, -1.0), 1.5));
    let s = RfmSettings::default();
    assert!(close(regularisation_mani(0.0, 0.0, &s), 1.0));
    assert!(close(regularisation_mani(1.0, 0.5, &s), (-2.0f64).exp()));
    assert!(close(regularisation_loco(0.05, &s), (-1.0f64).exp()));
    let b = BasicTerms { action_rate: 2.0, action_smoothness: 3.0, collision: 1.0, alive: 1.0, power: 100.0, torque: 1000.0, torque_rate: 0.5 };
    // -0.006 - 0.003 - 5 + 2 - 0.033 - 0.04 - 0.05
    assert!(close(b.weighted(&BasicWeights::default()), -3.132));
}

#[test]
fn prioritisation_lets_orientation_count_only_once_position_is_good() {
    let s = RfmSettings::default();
    let reward = |d_p: f64, d_theta: f64| {
        let (ep, eo) = (r_ep(d_p, s.sigma_m), r_eo(d_theta, s.sigma_s));
        prioritise(1.0, micro_enhance(ep, s.micro_m), ep, micro_enhance(eo, s.micro_m))
    };
    // Far away (1 m): the orientation, from 1 rad to exact, is worth almost nothing ...
    let far = reward(1.0, 0.0) - reward(1.0, 1.0);
    // ... at the target it is worth most of the position term's range.
    let near = reward(0.0, 0.0) - reward(0.0, 1.0);
    assert!(near > 1.0, "{near}");
    assert!(far < 0.02 * near, "far {far}, near {near}");
    // The derivative form of the seed: d r / d r_eo = r_ep, d r / d r_ep = 1 + r_eo (reg = 1,
    // no enhancement).
    let (ep, eo, h) = (0.3, 0.6, 1e-6);
    let r = |ep: f64, eo: f64| prioritise(1.0, ep, ep, eo);
    assert!(((r(ep, eo + h) - r(ep, eo - h)) / (2.0 * h) - ep).abs() < 1e-8);
    assert!(((r(ep + h, eo) - r(ep - h, eo)) / (2.0 * h) - (1.0 + eo)).abs() < 1e-8);
    // Regularisation first: with reg = 0 no tracking reward remains.
    assert_eq!(prioritise(0.0, 2.0, 1.0, 2.0), 0.0);
}

#[test]
fn micro_enhancement_steepens_only_near_the_target() {
    let m = RfmSettings::default().micro_m;
    let slope = |d: f64, enhanced: bool| {
        let f = |d: f64| {
            let r = r_ep(d, 0.25);
            if enhanced {
                micro_enhance(r, m)
            } else {
                r
            }
        };
        (f(d + 1e-6) - f(d - 1e-6)) / 2e-6
    };
    assert!(slope(0.005, true) / slope(0.005, false) > 5.0, "steeper within millimetres");
    assert!((slope(0.5, true) / slope(0.5, false) - 1.0).abs() < 1e-3, "unchanged at 0.5 m");
}

fn input<'a>(d_p: f64, eps_ref: f64, action: Option<&'a [f64]>, tau: &'a [f64]) -> RfmInput<'a> {
    RfmInput {
        d_p,
        d_theta_frobenius: 0.0,
        eps_ref,
        all_wheels_contact: true,
        collision: false,
        alive: true,
        arm_q: &[0.1, -0.2],
        arm_q_static: &[0.0, 0.0],
        action,
        tau,
        qdot: &[1.0, 2.0],
        tau_limit: &[10.0, 20.0],
        base_angular_velocity_sq: 0.0,
        base_linear_velocity_xy_sq: 0.0,
        projected_gravity_xy_sq: 0.0,
        nominal_dev_m: 0.0,
        target_bearing_rad: 0.0,
        wheel_load_share: 1.0,
    }
}

#[test]
fn a_step_accumulates_the_error_weighted_by_one_minus_d_and_tracks_the_histories() {
    let arm_span = 0.65;
    let mut rfm = Rfm::new(RfmSettings::default(), arm_span).unwrap();
    let d = wqm_models::PhaseVariable::from_arm_span(arm_span);
    let mut expected_e = 0.0;
    let actions = [[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]];
    let taus = [[1.0, 2.0], [3.0, 2.0], [3.0, 6.0]];
    let mut terms = Vec::new();
    for k in 0..3 {
        let eps_ref = 2.0 - 0.5 * k as f64;
        let t = rfm.step(&input(0.1 * (k + 1) as f64, eps_ref, Some(&actions[k]), &taus[k]));
        assert!(close(t.d, d.d(eps_ref)));
        assert!(close(t.eps, 2.0 * 0.1 * (k + 1) as f64));
        expected_e += (1.0 - d.d(eps_ref)) * t.eps;
        assert!(close(t.e_cb, expected_e) && close(rfm.cumulative(), expected_e));
        terms.push(t);
    }
    // Action rate from the second step on, smoothness from the third.
    assert_eq!((terms[0].basic.action_rate, terms[0].basic.action_smoothness), (0.0, 0.0));
    assert!(close(terms[1].basic.action_rate, 1.0) && terms[1].basic.action_smoothness == 0.0);
    // a2 - 2 a1 + a0 = [1 - 2 + 0, 2 - 0 + 0]
    assert!(close(terms[2].basic.action_rate, 4.0) && close(terms[2].basic.action_smoothness, 1.0 + 4.0));
    // Torque rate |3 - 1| / 10 + 0; power |1 x 1| + |2 x 2|; torque 1 + 4.
    assert!(close(terms[1].basic.torque_rate, 0.2));
    assert!(close(terms[0].basic.power, 5.0) && close(terms[0].basic.torque, 5.0));
    assert!(close(terms[0].r_sa, 0.3));
    // The potential term rewards progress: eps grew 0.2 -> 0.4, so it is negative.
    assert!(close(terms[1].r_pb, 0.99 * -0.4 + 0.2));
    // The fused reward is the seed's formula of its own terms.
    for t in &terms {
        assert!(close(t.total, fuse(t.d, t.r_mani, t.r_loco, t.r_basic)));
    }
    // A reset forgets the cumulative error and the histories.
    rfm.reset();
    let t = rfm.step(&input(0.1, 2.0, Some(&actions[2]), &taus[2]));
    assert!(close(t.e_cb, (1.0 - d.d(2.0)) * 0.2) && t.basic.action_rate == 0.0 && t.basic.torque_rate == 0.0 && t.r_pb == 0.0);
}

#[test]
fn the_seeds_ablations_change_only_what_they_name() {
    let tau = [1.0, 2.0];
    let run = |fusion: Fusion| {
        let mut rfm = Rfm::new(RfmSettings { fusion, ..RfmSettings::default() }, 0.65).unwrap();
        rfm.step(&input(0.2, 0.5, None, &tau))
    };
    let full = run(Fusion::Rfm);
    let no_fusion = run(Fusion::seed("no_loco_mani_fusion").unwrap());
    assert!(close(no_fusion.total, 1.2 * full.r_mani + 0.4 * full.r_loco + full.r_basic));
    let no_rp = run(Fusion::seed("no_prioritisation").unwrap());
    let w = [2.0, 3.0, 3.0, -0.6, 3.0, 1.5];
    let expected = w[0] * full.r_ep_star + w[1] * full.r_eo_star + w[2] * full.r_pb + w[3] * full.r_cb + w[4] * full.reg_mani + w[5] * full.r_ac;
    assert!(close(no_rp.r_mani, expected));
    let no_enh = run(Fusion::NoEnhancement);
    let m = full.reg_mani;
    assert!(close(no_enh.r_mani, m + m * (2.0 * full.r_ep + 2.0 * full.r_ep * full.r_eo) + full.r_pb + full.r_ac));
    let no_rfm = run(Fusion::seed("no_rfm").unwrap());
    let r_mani = full.reg_mani + 2.0 * full.r_ep + 3.0 * full.r_eo + 3.0 * full.r_pb + full.r_ac;
    assert!(close(no_rfm.r_mani, r_mani) && close(no_rfm.total, 1.2 * r_mani + 0.5 * full.r_loco + full.r_basic));
    assert!(Fusion::seed("no_such").is_none());
}

#[test]
fn settings_from_toml_refuse_unknown_keys_and_bad_values() {
    let s: RfmSettings = toml::from_str("micro_m = 4.0\n[fusion]\nkind = \"no_loco_mani_fusion\"\nweights = [1.2, 0.4, 1.0]\n").unwrap();
    assert_eq!(s.micro_m, 4.0);
    assert!(toml::from_str::<RfmSettings>("micro = 4.0").is_err());
    let bad = RfmSettings { micro_m: 1.0, ..RfmSettings::default() };
    assert!(bad.validate().unwrap_err().contains("micro_m"));
    assert!(Rfm::new(RfmSettings { sigma_m: 0.0, ..RfmSettings::default() }, 0.65).unwrap_err().contains("sigma_m"));
}

#[test]
fn the_hold_factor_charges_trunk_motion_near_the_target_only_and_is_off_by_default() {
    let off = RfmSettings::default();
    assert_eq!(off.hold_velocity_sq, None);
    for (d_p, v2) in [(0.0, 0.0), (0.0, 1.0), (0.02, 0.25), (1.0, 4.0)] {
        assert_eq!(regularisation_hold(d_p, v2, &off), 1.0, "off by default, d_p {d_p}, v^2 {v2}");
    }
    let s: RfmSettings = toml::from_str("hold_velocity_sq = 0.01\nhold_sigma_m = 0.05\n").unwrap();
    assert_eq!(s.hold_velocity_sq, Some(0.01));
    // exp(-exp(-d_p / 0.05) v^2 / 0.01): at the target, 0.1 m/s costs e^-1 ...
    assert!(close(regularisation_hold(0.0, 0.01, &s), (-1.0f64).exp()));
    // ... one gate length off, exp(-e^-1) ...
    assert!(close(regularisation_hold(0.05, 0.01, &s), (-(-1.0f64).exp()).exp()));
    // ... and a trunk driving at 1 m/s toward a target 1 m away pays almost nothing.
    let far = regularisation_hold(1.0, 1.0, &s);
    assert!(far < 1.0 && far > 0.9999, "{far}");
    assert_eq!(regularisation_hold(0.0, 0.0, &s), 1.0, "a still trunk is not charged");
    // A step's manipulation regularisation is the product of both factors, off and on.
    let tau = [1.0, 2.0];
    let mut x = input(0.03, 0.0, None, &tau);
    x.base_angular_velocity_sq = 0.2;
    x.nominal_dev_m = 0.1;
    x.base_linear_velocity_xy_sq = 0.04;
    let plain = regularisation_mani(0.2, 0.1, &off);
    let t_off = Rfm::new(off.clone(), 0.65).unwrap().step(&x);
    assert_eq!(t_off.reg_mani, plain, "unchanged without the setting");
    let t_on = Rfm::new(s.clone(), 0.65).unwrap().step(&x);
    assert!(close(t_on.reg_mani, plain * (-(-0.6f64).exp() * 4.0).exp()));
    assert!(t_on.r_mani < t_off.r_mani, "the drift lowers the manipulation reward");
    // Bad values are refused by name.
    for bad in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        let e = RfmSettings { hold_velocity_sq: Some(bad), ..RfmSettings::default() }.validate().unwrap_err();
        assert!(e.contains("hold_velocity_sq"), "{e}");
    }
    let e = Rfm::new(RfmSettings { hold_sigma_m: 0.0, ..s }, 0.65).unwrap_err();
    assert!(e.contains("hold_sigma_m"), "{e}");
}

#[test]
fn the_targets_bearing_is_measured_from_the_trunks_heading_in_the_horizontal_plane() {
    use nalgebra::{Matrix3, Rotation3, Vector3};
    let origin = Vector3::new(1.0, 2.0, 0.5);
    let level = Matrix3::identity();
    // Ahead, to the left, to the right, behind (on the -pi side of atan2 at y = -0).
    assert!(close(target_bearing(&level, &origin, &Vector3::new(2.0, 2.0, 0.9)), 0.0));
    assert!(close(target_bearing(&level, &origin, &Vector3::new(1.0, 3.0, 0.1)), std::f64::consts::FRAC_PI_2));
    assert!(close(target_bearing(&level, &origin, &Vector3::new(1.0, 1.5, 0.5)), -std::f64::consts::FRAC_PI_2));
    assert!(close(target_bearing(&level, &origin, &Vector3::new(0.0, 2.0, 0.5)).abs(), std::f64::consts::PI));
    // A trunk turned by 30 degrees sees a target at 45 degrees in the world at 15.
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
    let b = target_bearing(yaw.matrix(), &origin, &(origin + Vector3::new(1.0, 1.0, 0.3)));
    assert!((b - 15f64.to_radians()).abs() < 1e-12, "{b}");
    // A pitch does not change the bearing (the heading is projected), a roll of the turned trunk
    // neither, the target's height neither.
    let pitched = yaw * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.4) * Rotation3::from_axis_angle(&Vector3::x_axis(), -0.3);
    let b = target_bearing(pitched.matrix(), &origin, &(origin + Vector3::new(1.0, 1.0, -0.4)));
    assert!((b - 15f64.to_radians()).abs() < 1e-12, "{b}");
    // Degenerate: the target straight above the origin.
    assert_eq!(target_bearing(&level, &origin, &(origin + Vector3::new(0.0, 0.0, 1.0))), 0.0);
}

/// One step's manipulation regularisation with `on` is that without it (`off`, our plain one at
/// `x`'s angular velocity and no nominal deviation) times `factor`; the loco group is unchanged,
/// and the manipulation reward is lower whenever the factor is below 1.
fn takes_the_factor_in_the_manipulation_group_only(off: &RfmSettings, on: &RfmSettings, x: &RfmInput<'_>, factor: f64) {
    let t_off = Rfm::new(off.clone(), 0.65).unwrap().step(x);
    assert_eq!(t_off.reg_mani, regularisation_mani(x.base_angular_velocity_sq, x.nominal_dev_m, off), "unchanged without the setting");
    let t_on = Rfm::new(on.clone(), 0.65).unwrap().step(x);
    assert!(close(t_on.reg_mani, t_off.reg_mani * factor), "{} against {} x {factor}", t_on.reg_mani, t_off.reg_mani);
    assert_eq!(t_on.reg_loco, t_off.reg_loco);
    if factor < 1.0 {
        assert!(t_on.r_mani < t_off.r_mani, "the factor lowers the manipulation reward");
    } else {
        assert_eq!(t_on.r_mani, t_off.r_mani, "a factor of 1 costs nothing");
    }
}

#[test]
fn the_facing_factor_charges_the_bearing_beyond_its_dead_zone_only_and_is_off_by_default() {
    let off = RfmSettings::default();
    assert_eq!(off.face_bearing_sq, None);
    for b in [0.0, 1.0, -2.5, std::f64::consts::PI] {
        assert_eq!(regularisation_face(b, &off), 1.0, "off by default, bearing {b}");
    }
    let s: RfmSettings = toml::from_str("face_bearing_sq = 0.5\nface_dead_zone_rad = 0.5\n").unwrap();
    assert_eq!(s.face_bearing_sq, Some(0.5));
    // Inside the dead zone, on either side, it is 1; beyond it exp(-(|b| - 0.5)^2 / 0.5).
    assert_eq!(regularisation_face(0.5, &s), 1.0);
    assert_eq!(regularisation_face(-0.3, &s), 1.0);
    assert!(close(regularisation_face(1.5, &s), (-2.0f64).exp()));
    assert!(close(regularisation_face(-1.5, &s), (-2.0f64).exp()));
    let behind = regularisation_face(std::f64::consts::PI, &s);
    assert!(behind < regularisation_face(2.0, &s) && behind > 0.0, "{behind}");
    let tau = [1.0, 2.0];
    let mut x = input(0.03, 0.0, None, &tau);
    x.base_angular_velocity_sq = 0.2;
    x.target_bearing_rad = 1.5;
    takes_the_factor_in_the_manipulation_group_only(&off, &s, &x, (-2.0f64).exp());
    // Bad values are refused by name.
    for bad in [0.0, -0.5, f64::NAN, f64::INFINITY] {
        let e = RfmSettings { face_bearing_sq: Some(bad), ..RfmSettings::default() }.validate().unwrap_err();
        assert!(e.contains("face_bearing_sq"), "{e}");
    }
    for bad in [-0.1, std::f64::consts::PI, f64::NAN] {
        let e = RfmSettings { face_dead_zone_rad: bad, ..s.clone() }.validate().unwrap_err();
        assert!(e.contains("face_dead_zone_rad"), "{e}");
    }
}

#[test]
fn the_wheel_load_share_is_the_smallest_load_over_the_mean_and_zero_when_nothing_carries() {
    assert_eq!(wheel_load_share([100.0, 100.0, 100.0, 100.0]), 1.0, "an even load");
    // Mean 100: the smallest, 40, is 0.4 of it.
    assert!(close(wheel_load_share([160.0, 100.0, 40.0, 100.0]), 0.4));
    assert_eq!(wheel_load_share([344.0, 164.0, 61.0, 0.0]), 0.0, "a wheel off the ground");
    // A wheel pulled (a negative reading) is on the tipping edge too, not below it.
    assert_eq!(wheel_load_share([200.0, 200.0, 10.0, -5.0]), 0.0);
    assert_eq!(wheel_load_share([0.0; 4]), 0.0, "airborne");
    assert_eq!(wheel_load_share([100.0, f64::NAN, 100.0, 100.0]), 0.0, "a bad reading");
    assert_eq!(wheel_load_share([100.0, f64::INFINITY, 100.0, 100.0]), 0.0);
    assert_eq!(wheel_load_share([0.0; 0]), 1.0, "no wheels: nothing to charge");
}

#[test]
fn the_support_factor_charges_a_wheels_load_below_its_share_only_and_is_off_by_default() {
    let off = RfmSettings::default();
    assert_eq!((off.support_load_sq, off.support_load_share), (None, 0.3));
    for w in [0.0, 0.2, 1.0] {
        assert_eq!(regularisation_support(w, &off), 1.0, "off by default, share {w}");
    }
    let s: RfmSettings = toml::from_str("support_load_sq = 0.05\nsupport_load_share = 0.4\n").unwrap();
    assert_eq!((s.support_load_sq, s.support_load_share), (Some(0.05), 0.4));
    // At or above the share it is 1; below it exp(-(0.4 - w)^2 / 0.05).
    assert_eq!(regularisation_support(0.4, &s), 1.0);
    assert_eq!(regularisation_support(0.9, &s), 1.0);
    assert!(close(regularisation_support(0.2, &s), (-0.8f64).exp()));
    assert!(close(regularisation_support(0.0, &s), (-3.2f64).exp()));
    let tau = [1.0, 2.0];
    let mut x = input(0.03, 0.0, None, &tau);
    x.base_angular_velocity_sq = 0.2;
    x.wheel_load_share = 0.2;
    takes_the_factor_in_the_manipulation_group_only(&off, &s, &x, (-0.8f64).exp());
    takes_the_factor_in_the_manipulation_group_only(&off, &s, &RfmInput { wheel_load_share: 0.8, ..x }, 1.0);
    // Bad values are refused by name.
    for bad in [0.0, -0.5, f64::NAN, f64::INFINITY] {
        let e = RfmSettings { support_load_sq: Some(bad), ..RfmSettings::default() }.validate().unwrap_err();
        assert!(e.contains("support_load_sq"), "{e}");
    }
    for bad in [-0.1, 1.5, f64::NAN] {
        let e = RfmSettings { support_load_share: bad, ..s.clone() }.validate().unwrap_err();
        assert!(e.contains("support_load_share") && e.contains("[0, 1]"), "{e}");
    }
}

#[test]
fn the_displacement_scale_is_sigma_s_unless_set_and_refused_when_not_positive() {
    let tau = [1.0, 2.0];
    // eps = 2 d_p = 0.6 against eps_ref 3: a lag of 2.4, 2.1 beyond the release of 0.3.
    let x = input(0.3, 3.0, None, &tau);
    let seed = Rfm::new(RfmSettings::default(), 0.65).unwrap().step(&x);
    assert!(close(seed.r_dw, (-2.1f64 / 0.5).exp()), "{}", seed.r_dw);
    let s: RfmSettings = toml::from_str("dw_sigma = 2.0\n").unwrap();
    assert_eq!(s.dw_sigma, Some(2.0));
    let wide = Rfm::new(s.clone(), 0.65).unwrap().step(&x);
    assert!(close(wide.r_dw, (-2.1f64 / 2.0).exp()), "{}", wide.r_dw);
    assert!(wide.r_loco > seed.r_loco, "the lagging step earns more of the locomotion group");
    assert_eq!(wide.r_eo, seed.r_eo, "r_eo keeps sigma_s");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = RfmSettings { dw_sigma: Some(bad), ..RfmSettings::default() }.validate().unwrap_err();
        assert!(e.contains("dw_sigma"), "{e}");
    }
}

#[test]
fn the_pace_term_pays_the_share_of_the_references_progress_and_is_off_by_default() {
    // The reference falls by 0.02 and eps by 0.01: half its pace, exp(-(1 - 0.5)^2 / 0.5^2).
    assert!(close(r_pace(2.0, 1.99, 3.0, 2.98, 0.5), (-1.0f64).exp()));
    assert!(close(r_pace(2.0, 1.98, 3.0, 2.98, 0.5), 1.0), "at the reference's pace");
    assert!(close(r_pace(2.0, 1.95, 3.0, 2.98, 0.5), (-(1.5f64 / 0.5).powi(2)).exp()), "rushing at 2.5 times it");
    assert_eq!(r_pace(2.0, 1.9, 0.0, 0.0, 0.5), 0.0, "a reference at rest pays nothing");
    let tau = [1.0, 2.0];
    // A policy 2.4 SE(3) units behind the reference (r_dw ~ e^-4.2) that closes at its rate, 0.05 per step.
    let run = |s: RfmSettings| {
        let mut rfm = Rfm::new(s, 0.65).unwrap();
        (0..3).map(|k| rfm.step(&input(1.5 - 0.025 * k as f64, 0.6 - 0.05 * k as f64, None, &tau))).collect::<Vec<_>>()
    };
    let seed = run(RfmSettings::default());
    let s: RfmSettings = toml::from_str("pace_weight = 2.0\npace_sigma = 0.25\n").unwrap();
    assert_eq!((s.pace_weight, s.pace_sigma), (2.0, 0.25));
    let paced = run(s);
    assert_eq!(seed[0].r_pace, 0.0, "no previous step");
    for (a, b) in seed.iter().zip(&paced).skip(1) {
        assert!(close(a.r_pace, 1.0) && close(b.r_pace, 1.0));
        // Off by default: the seed's group, reg + reg r_dw - w_sa r_sa.
        assert!(close(a.r_loco, r_loco(a.reg_loco, a.r_dw, 0.15, a.r_sa)));
        assert!(close(b.r_loco, a.r_loco + 2.0 * b.reg_loco), "{} {}", b.r_loco, a.r_loco);
        assert_eq!(a.r_mani, b.r_mani, "the manipulation group is untouched");
    }
    // In place of reg_l alone: the group is pace_weight reg_l r_pace + reg_l r_dw - w_sa r_sa.
    let in_place = run(RfmSettings { pace_weight: 2.0, pace_sigma: 0.25, pace_in_place: true, ..RfmSettings::default() });
    for (a, b) in paced.iter().zip(&in_place) {
        assert!(close(b.r_loco, a.r_loco - a.reg_loco), "{} {}", b.r_loco, a.r_loco);
    }
    assert!(close(in_place[0].r_loco, in_place[0].reg_loco * in_place[0].r_dw - 0.15 * in_place[0].r_sa), "standing pays no reg_l");
    // A new episode starts without a previous step.
    let mut rfm = Rfm::new(RfmSettings { pace_weight: 1.0, ..RfmSettings::default() }, 0.65).unwrap();
    rfm.step(&input(1.5, 3.0, None, &tau));
    rfm.reset();
    assert_eq!(rfm.step(&input(1.4, 2.9, None, &tau)).r_pace, 0.0);
    for (field, s) in [
        ("pace_weight", RfmSettings { pace_weight: -1.0, ..RfmSettings::default() }),
        ("pace_weight", RfmSettings { pace_weight: f64::NAN, ..RfmSettings::default() }),
        ("pace_sigma", RfmSettings { pace_sigma: 0.0, ..RfmSettings::default() }),
    ] {
        let e = s.validate().unwrap_err();
        assert!(e.contains(field), "{e}");
    }
}
