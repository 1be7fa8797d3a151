//! Where a control tick's time goes: QPs and interior-point iterations per tick, solve and
//! tick time (mean and median over 1800 ticks after 200 of warm-up), for the weighted and the
//! hierarchical controller on the `wbc_tick` bench's problem (`benches/common`: standing, four
//! wheel contacts, the EE target 5 cm away, the state swaying a little each tick). Settings
//! come from an optional TOML file, so that variants (levels, solver tolerance, ...) compare
//! without a rebuild: `cargo run --release -p wqm-wbc --example tick_probe -- [SETTINGS.toml]`.

#[path = "../benches/common/mod.rs"]
mod common;

use wqm_models::{Controller, Measurement, Robot};
use wqm_wbc::{Mode, WbcSettings};

fn main() {
    let robot = Robot::wqm().expect("embedded robot");
    let common::Standing { q0, reach: command, .. } = common::standing(&robot);
    let contact = [true; 4];
    let file = std::env::args().nth(1);
    for mode in [Mode::Weighted, Mode::Hierarchical] {
        let s = match &file {
            Some(f) => WbcSettings::from_toml_file(f).expect("settings"),
            None => WbcSettings::default(),
        };
        let (mut ctrl, mut q, mut v) = common::started(&robot, mode, s, &q0);
        let mut tau = vec![0.0; 22];
        let (mut iterations, mut qps, mut direct, mut solve) = (0u64, 0usize, 0usize, 0.0);
        let mut ticks = Vec::new();
        for k in 1..=2000u64 {
            common::sway(k, &q0, &mut q, &mut v);
            let m = Measurement { t_s: 0.002 * k as f64, q: &q, v: &v, wheel_contact: &contact };
            ctrl.control(&m, &command, &mut tau);
            let st = ctrl.status();
            assert!(st.fallback.is_none(), "tick {k}: {:?}", st.fallback);
            if k > 200 {
                iterations += st.iterations as u64;
                qps += st.qps;
                direct += st.direct_qps;
                solve += st.solve_time_s;
                ticks.push(st.tick_time_s);
            }
        }
        let n = ticks.len() as f64;
        let mean = ticks.iter().sum::<f64>() / n;
        ticks.sort_by(f64::total_cmp);
        println!(
            "{mode:?}: {:.2} QPs ({:.2} direct) and {:.2} iterations per tick, solve {:.0} us, tick {:.0} us mean, {:.0} us median, {:.0} us max",
            qps as f64 / n,
            direct as f64 / n,
            iterations as f64 / n,
            solve / n * 1e6,
            mean * 1e6,
            ticks[ticks.len() / 2] * 1e6,
            ticks[ticks.len() - 1] * 1e6,
        );
    }
}
