//! SVG plots of a comparison (plotters, SVG backend: text stays text, no font files needed):
//! `ee_error.svg`, the EE position and orientation errors over time per controller (mean over
//! the successful trials at each logged step), and `summary.svg`, success rate and the mean
//! tracking errors with one-standard-deviation bars per controller.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use crate::metrics::Summary;

/// One logged step of a curve: `(t, sum of d_p, sum of d_theta, trials summed)`.
pub type CurvePoint = (f64, f64, f64, usize);

/// One bar panel: its label and the `(mean, standard deviation)` it shows.
type BarMetric = (&'static str, fn(&Summary) -> (f64, f64));

/// Per controller: sums of the errors at each logged step over successful trials.
#[derive(Clone, Debug, Default)]
pub struct ErrorCurves {
    /// `(controller, one point per logged step)`.
    pub curves: Vec<(String, Vec<CurvePoint>)>,
}

impl ErrorCurves {
    /// Adds one successful trial's `(t, d_p, d_theta)` samples.
    pub fn add(&mut self, controller: &str, series: &[(f64, f64, f64)]) {
        let idx = match self.curves.iter().position(|(c, _)| c == controller) {
            Some(i) => i,
            None => {
                self.curves.push((controller.to_string(), Vec::new()));
                self.curves.len() - 1
            }
        };
        let curve = &mut self.curves[idx].1;
        for (k, (t, p, r)) in series.iter().enumerate() {
            if curve.len() <= k {
                curve.push((*t, 0.0, 0.0, 0));
            }
            let c = &mut curve[k];
            c.1 += p;
            c.2 += r;
            c.3 += 1;
        }
    }

    /// Adds the trials of the text of a `steps.csv` (header included), counting only the
    /// trials given as successful `(controller, trial)` pairs.
    pub fn add_steps_csv(&mut self, text: &str, successful: &[(String, u64)]) -> Result<()> {
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .ok_or_else(|| anyhow!("steps.csv has no column {name}"))
        };
        let (c_ctrl, c_trial, c_t, c_p, c_r) = (
            col("controller")?,
            col("trial")?,
            col("t_s")?,
            col("ee_pos_err_m")?,
            col("ee_rot_err_rad")?,
        );
        let out = self;
        let mut current: Option<(String, u64)> = None;
        let mut series = Vec::new();
        let flush =
            |key: &Option<(String, u64)>, series: &mut Vec<(f64, f64, f64)>, out: &mut Self| {
                if let Some(k) = key {
                    if successful.contains(k) {
                        out.add(&k.0, series);
                    }
                }
                series.clear();
            };
        for line in lines {
            let cells: Vec<&str> = line.split(',').collect();
            let key = (cells[c_ctrl].to_string(), cells[c_trial].parse::<u64>()?);
            if current.as_ref() != Some(&key) {
                flush(&current, &mut series, out);
                current = Some(key);
            }
            series.push((
                cells[c_t].parse()?,
                cells[c_p].parse()?,
                cells[c_r].parse()?,
            ));
        }
        flush(&current, &mut series, out);
        Ok(())
    }
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plot: {e}")
}

/// Writes `ee_error.svg`: two panels, position and orientation error against time.
pub fn ee_error_svg(path: &Path, scenario: &str, curves: &ErrorCurves) -> Result<()> {
    let root = SVGBackend::new(path, (900, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((2, 1));
    let t_max = curves
        .curves
        .iter()
        .flat_map(|(_, c)| c.iter().map(|x| x.0))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    for (panel, (label, pick)) in panels.iter().zip([
        ("EE position error d_p (m)", 1usize),
        ("EE orientation error d_theta (rad)", 2),
    ]) {
        let value = |x: &CurvePoint| {
            if pick == 1 {
                x.1 / x.3 as f64
            } else {
                x.2 / x.3 as f64
            }
        };
        let y_max = curves
            .curves
            .iter()
            .flat_map(|(_, c)| c.iter().filter(|x| x.3 > 0).map(value))
            .fold(0.0f64, f64::max)
            .max(1e-6)
            * 1.05;
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{scenario}: {label}, mean over successful trials"),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(label)
            .draw()
            .map_err(err)?;
        for (i, (name, c)) in curves.curves.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(
                    c.iter().filter(|x| x.3 > 0).map(|x| (x.0, value(x))),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// Writes `summary.svg`: success rate, position and orientation error (mean and one standard
/// deviation) per controller.
pub fn summary_svg(path: &Path, scenario: &str, rows: &[(String, String, Summary)]) -> Result<()> {
    let root = SVGBackend::new(path, (900, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 3));
    let n = rows.len().max(1);
    let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let metrics: [BarMetric; 3] = [
        ("success rate (%)", |s| (100.0 * s.success_rate, 0.0)),
        ("d_p (m)", |s| (s.ee_pos_err_m, s.ee_pos_err_std_m)),
        ("d_theta (rad)", |s| {
            (s.ee_rot_err_rad, s.ee_rot_err_std_rad)
        }),
    ];
    for (panel, (label, f)) in panels.iter().zip(metrics.iter()) {
        let values: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| f(&r.2))
            .map(|(m, s)| {
                (
                    if m.is_nan() { 0.0 } else { m },
                    if s.is_nan() { 0.0 } else { s },
                )
            })
            .collect();
        let y_max = values
            .iter()
            .map(|(m, s)| m + s)
            .fold(0.0f64, f64::max)
            .max(1e-6)
            * 1.2;
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{scenario}: {label}"), ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..n as f64, 0.0..y_max)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .draw()
            .map_err(err)?;
        for (i, (m, s)) in values.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let x0 = i as f64 + 0.2;
            let x1 = i as f64 + 0.8;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, 0.0), (x1, *m)],
                    color.filled(),
                )))
                .map_err(err)?;
            let xc = i as f64 + 0.5;
            let name = names[i].clone();
            chart
                .draw_series(std::iter::once(Text::new(
                    name,
                    (x0, (m + s) + 0.03 * y_max),
                    ("sans-serif", 13).into_font(),
                )))
                .map_err(err)?;
            if *s > 0.0 {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(xc, m - s), (xc, m + s)],
                        BLACK.stroke_width(2),
                    )))
                    .map_err(err)?;
            }
        }
    }
    root.present().map_err(err)
}
