//! PPO's arithmetic against hand-computed small cases.

use wqm_train::ppo::*;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

#[test]
fn gae_matches_the_recursion_by_hand() {
    // gamma = lambda = 0.5; rewards 1, 2, 3; values 0.5, 1, 1.5; V after the last step 2.
    // t=2: delta 3 + 0.5 x 2 - 1.5 = 2.5
    // t=1: delta 2 + 0.5 x 1.5 - 1 = 1.75, A = 1.75 + 0.25 x 2.5 = 2.375
    // t=0: delta 1 + 0.5 x 1 - 0.5 = 1, A = 1 + 0.25 x 2.375 = 1.59375
    let (adv, ret) = gae(&[1.0, 2.0, 3.0], &[0.5, 1.0, 1.5], &[false; 3], &[2.0], 0.5, 0.5);
    for (a, b) in adv.iter().zip([1.59375, 2.375, 2.5]) {
        assert!(close(*a, b), "{adv:?}");
    }
    for (a, b) in ret.iter().zip([2.09375, 3.375, 4.0]) {
        assert!(close(*a, b), "{ret:?}");
    }
    // A termination after step 1 cuts the bootstrap and the recursion there:
    // t=1: delta 2 - 1 = 1, A = 1; t=0: A = 1 + 0.25 x 1 = 1.25.
    let (adv, _) = gae(&[1.0, 2.0, 3.0], &[0.5, 1.0, 1.5], &[false, true, false], &[2.0], 0.5, 0.5);
    for (a, b) in adv.iter().zip([1.25, 1.0, 2.5]) {
        assert!(close(*a, b), "{adv:?}");
    }
}

#[test]
fn gae_keeps_environments_apart_in_a_step_major_buffer() {
    // Env 0 as above, env 1 all zeros: interleaved [t0e0, t0e1, t1e0, ...].
    let rewards = [1.0, 0.0, 2.0, 0.0, 3.0, 0.0];
    let values = [0.5, 0.0, 1.0, 0.0, 1.5, 0.0];
    let (adv, _) = gae(&rewards, &values, &[false; 6], &[2.0, 0.0], 0.5, 0.5);
    for (a, b) in adv.iter().zip([1.59375, 0.0, 2.375, 0.0, 2.5, 0.0]) {
        assert!(close(*a, b), "{adv:?}");
    }
}

#[test]
fn timeouts_are_bootstrapped_through_the_reward() {
    let mut r = [1.0, 1.0];
    bootstrap_timeouts(&mut r, &[4.0, 4.0], &[false, true], 0.5);
    assert_eq!(r, [1.0, 3.0]);
}

#[test]
fn losses_and_kl_match_hand_computed_values() {
    // max(-1.5, -1.2), max(-0.5, -0.8), max(2, 2): mean of -1.2, -0.5, 2 = 0.1
    assert!(close(surrogate_loss(&[1.5, 0.5, 1.0], &[1.0, 1.0, -2.0], 0.2), 0.1));
    // Clipped values 0.7, 2.3: max(1, 1.69) both times.
    assert!(close(value_loss(&[1.0, 2.0], &[0.5, 2.5], &[2.0, 1.0], 0.2, true), 1.69));
    assert!(close(value_loss(&[1.0, 2.0], &[0.5, 2.5], &[2.0, 1.0], 0.2, false), 1.0));
    // KL of N(1, 1) to N(0, 1) is 1/2; of N(0, 1) to N(0, 2): ln 2 + 1/8 - 1/2.
    assert!(close(gaussian_kl(&[0.0], &[1.0], &[1.0], &[1.0], 1), 0.5));
    assert!(close(gaussian_kl(&[0.0], &[2.0], &[0.0], &[1.0], 1), 2f64.ln() + 0.125 - 0.5));
    // Two samples of two dimensions: summed over dimensions, averaged over samples.
    assert!(close(gaussian_kl(&[0.0, 0.0, 0.0, 0.0], &[1.0; 4], &[1.0, 1.0, 0.0, 0.0], &[1.0; 4], 2), 0.5));
}

#[test]
fn the_learning_rate_follows_the_kl_target() {
    let mut lr = AdaptiveLr { lr: 1e-3, desired_kl: 0.01, min: 1e-5 };
    assert!(close(lr.update(0.05), 1e-3 / 1.5));
    assert!(close(lr.update(0.01), 1e-3 / 1.5), "inside the band: unchanged");
    assert!(close(lr.update(0.001), 1e-3));
    assert_eq!(lr.update(0.0), 1e-3, "a zero KL (no update) leaves it");
    let mut low = AdaptiveLr { lr: 1.2e-5, desired_kl: 0.01, min: 1e-5 };
    assert_eq!(low.update(1.0), 1e-5);
    let mut lower = AdaptiveLr { lr: 1.2e-5, desired_kl: 0.01, min: 1e-7 };
    assert!(close(lower.update(1.0), 1.2e-5 / 1.5), "a lower floor lets it fall further");
    assert_eq!(AdaptiveLr { lr: 1.2e-7, ..lower }.update(1.0), 1e-7);
    let mut high = AdaptiveLr { lr: 9e-3, desired_kl: 0.01, min: 1e-5 };
    assert_eq!(high.update(1e-4), 1e-2);
}

#[test]
fn the_normalizer_in_batches_equals_the_moments_of_all_samples() {
    // 2 features, 7 samples, merged in batches of 3, 1 and 3.
    let data: Vec<f64> = (0..14).map(|i| ((i * 37 % 11) as f64) * 0.7 - 2.0 + if i % 2 == 0 { 10.0 } else { 0.0 }).collect();
    let mut n = Normalizer::new(2);
    n.update(&data[0..6]);
    n.update(&data[6..8]);
    n.update(&data[8..14]);
    assert_eq!(n.count, 7);
    for j in 0..2 {
        let xs: Vec<f64> = data.chunks(2).map(|s| s[j]).collect();
        let mean = xs.iter().sum::<f64>() / 7.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 7.0;
        assert!((n.mean[j] - mean).abs() < 1e-12 && (n.var[j] - var).abs() < 1e-12, "{j}: {} {} vs {mean} {var}", n.mean[j], n.var[j]);
    }
    let mut x = [n.mean[0] + n.var[0].sqrt(), n.mean[1]];
    n.normalize(&mut x);
    assert!(close(x[0], n.var[0].sqrt() / (n.var[0].sqrt() + 0.01)) && x[1] == 0.0);
}

#[test]
fn normalized_advantages_have_zero_mean_and_unit_spread() {
    let mut a = [1.0, 2.0, 3.0, 6.0];
    normalize_advantages(&mut a);
    let mean = a.iter().sum::<f64>() / 4.0;
    let var = a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
    assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-6);
}
