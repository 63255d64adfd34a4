//! A Markdown report of several runs with SVG plots, the document the source research wrote
//! by hand after a series of runs.
//!
//! [`write_report`] writes into one directory: `report.md`, one `run<N>-<label>.svg` per run
//! (per wheel, measured and simulated current after alignment above the error over time) and
//! `energy.svg` (absolute energy per run, simulated beside measured). [`render_markdown`] gives
//! the Markdown alone.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::{Aligned, AnalysisError, Result, RunAnalysis};

/// Name of the Markdown file.
pub const REPORT_FILE: &str = "report.md";
/// Name of the energy bar chart.
pub const ENERGY_SVG: &str = "energy.svg";
/// Most points drawn per series; longer series keep each bucket's minimum and maximum, so
/// spikes stay visible.
const MAX_POINTS: usize = 4000;

const MEASURED: RGBColor = RGBColor(0xd6, 0x27, 0x28);
const SIMULATED: RGBColor = RGBColor(0x1f, 0x77, 0xb4);

/// The file name of run `index`'s (0-based) plot: `run<index+1>-<label>.svg`, with characters
/// other than letters, digits, `-` and `_` in the label replaced by `_`.
pub fn run_svg_name(index: usize, label: &str) -> String {
    let safe: String = label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("run{}-{safe}.svg", index + 1)
}

/// Indices of `runs` ranked by measured absolute energy, lowest first.
pub fn ranked_by_energy(runs: &[RunAnalysis]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by(|&a, &b| {
        runs[a]
            .energy_j
            .measured
            .absolute
            .total_cmp(&runs[b].energy_j.measured.absolute)
    });
    order
}

/// `x` with `decimals` decimals, and without the sign of a value that rounds to zero
/// (a lag of −1e-16 s is `0.000` ms, not `-0.000`).
fn fixed(x: f64, decimals: usize) -> String {
    let scale = 10f64.powi(decimals as i32);
    format!("{:.*}", decimals, (x * scale).round() / scale + 0.0)
}

fn pass_fail(pass: bool) -> &'static str {
    if pass {
        "PASS"
    } else {
        "FAIL"
    }
}

/// The report as Markdown, with links to the SVGs that [`write_report`] writes beside it.
pub fn render_markdown(runs: &[RunAnalysis]) -> String {
    let mut md = String::from("# Analysis report\n\n");
    if runs.is_empty() {
        md.push_str("No runs.\n");
        return md;
    }
    // `write!` into a String cannot fail; the results are ignored for that reason.
    md.push_str("## Energy of all runs\n\n");
    md.push_str(
        "Ranked by measured absolute energy, lowest first. Energies in J, powers in W.\n\n",
    );
    md.push_str("| rank | run | E sim (J) | E meas (J) | error (%) | P sim (W) | P meas (W) | lag (ms) | limits |\n");
    md.push_str("|---:|---|---:|---:|---:|---:|---:|---:|---|\n");
    for (rank, &k) in ranked_by_energy(runs).iter().enumerate() {
        let run = &runs[k];
        let _ = writeln!(
            md,
            "| {} | [{}](#run-{}) | {:.3} | {:.3} | {:+.2} | {:.3} | {:.3} | {} | {} |",
            rank + 1,
            run.label,
            k + 1,
            run.energy_j.simulated.absolute,
            run.energy_j.measured.absolute,
            run.energy_rel_error_pct,
            run.mean_power_w.simulated,
            run.mean_power_w.measured,
            fixed(1e3 * run.lag_s, 3),
            pass_fail(run.pass),
        );
    }
    let _ = writeln!(md, "\n![Absolute energy per run]({ENERGY_SVG})\n");
    for (k, run) in runs.iter().enumerate() {
        let svg = run_svg_name(k, &run.label);
        let _ = writeln!(md, "<a id=\"run-{}\"></a>\n", k + 1);
        let _ = writeln!(md, "## Run {}: {}\n", k + 1, run.label);
        let _ = writeln!(
            md,
            "Overall lag {} ms (positive: the measurement lags). Energy (absolute) simulated {:.3} J, measured {:.3} J, error {:+.2} %. Plot: [{svg}]({svg})\n",
            fixed(1e3 * run.lag_s, 3),
            run.energy_j.simulated.absolute,
            run.energy_j.measured.absolute,
            run.energy_rel_error_pct,
        );
        if !run.drift_ppm.is_empty() {
            let drift: Vec<String> = run
                .drift_ppm
                .iter()
                .map(|(m, ppm)| format!("{m} {ppm:+.1} ppm"))
                .collect();
            let _ = writeln!(md, "Clock drift: {}.\n", drift.join(", "));
        }
        md.push_str("| wheel | lag (ms) | mean error (%) | std error (%) | RMSE (A) | max error (A) | E sim (J) | E meas (J) |\n");
        md.push_str("|---|---:|---:|---:|---:|---:|---:|---:|\n");
        for w in &run.wheels {
            let _ = writeln!(
                md,
                "| {} | {} | {:+.2} | {:.2} | {:.4} | {:.4} | {:.3} | {:.3} |",
                w.name,
                fixed(1e3 * w.lag_s, 3),
                w.mean_error_pct,
                w.std_error_pct,
                w.rmse_a,
                w.max_abs_error_a,
                w.energy_j.simulated.absolute,
                w.energy_j.measured.absolute,
            );
        }
        if run.wheels.iter().any(|w| !w.segments.is_empty()) {
            md.push_str("\n### Segments\n\nSteady: median |I| over the segment's second half; peak: max |I|.\n\n");
            md.push_str("| wheel | segment | start (s) | end (s) | steady sim (A) | steady meas (A) | peak sim (A) | peak meas (A) |\n");
            md.push_str("|---|---|---:|---:|---:|---:|---:|---:|\n");
            for w in &run.wheels {
                for s in &w.segments {
                    let _ = writeln!(
                        md,
                        "| {} | {} | {:.3} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |",
                        w.name,
                        s.kind.as_str(),
                        s.start_s,
                        s.end_s,
                        s.steady_current_a.simulated,
                        s.steady_current_a.measured,
                        s.peak_current_a.simulated,
                        s.peak_current_a.measured,
                    );
                }
            }
        }
        md.push_str("\n### Limits\n\n");
        if run.limits.is_empty() {
            md.push_str("No limits set.\n\n");
        } else {
            md.push_str("| limit | value | max | result |\n|---|---:|---:|---|\n");
            for l in &run.limits {
                let _ = writeln!(
                    md,
                    "| {} | {:.4} | {:.4} | {} |",
                    l.name,
                    l.value,
                    l.limit,
                    pass_fail(l.pass)
                );
            }
            let _ = writeln!(md, "\nOverall: **{}**\n", pass_fail(run.pass));
        }
    }
    md
}

/// Create `dir` and write `report.md` and the SVGs into it; returns the path of `report.md`.
pub fn write_report(dir: &Path, runs: &[RunAnalysis]) -> Result<PathBuf> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| AnalysisError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    for (k, run) in runs.iter().enumerate() {
        let path = dir.join(run_svg_name(k, &run.label));
        let svg = run_svg(run).map_err(|message| AnalysisError::Plot {
            path: path.clone(),
            message,
        })?;
        std::fs::write(&path, svg).map_err(io(&path))?;
    }
    if !runs.is_empty() {
        let path = dir.join(ENERGY_SVG);
        let svg = energy_svg(runs).map_err(|message| AnalysisError::Plot {
            path: path.clone(),
            message,
        })?;
        std::fs::write(&path, svg).map_err(io(&path))?;
    }
    let path = dir.join(REPORT_FILE);
    std::fs::write(&path, render_markdown(runs)).map_err(io(&path))?;
    Ok(path)
}

/// At most [`MAX_POINTS`] points of `(t, y)`: each bucket's minimum and maximum, in time order.
fn decimate(t: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let n = t.len().min(y.len());
    if n <= MAX_POINTS {
        return t.iter().copied().zip(y.iter().copied()).collect();
    }
    let bucket = n.div_ceil(MAX_POINTS / 2);
    let mut out = Vec::with_capacity(MAX_POINTS);
    for start in (0..n).step_by(bucket) {
        let end = (start + bucket).min(n);
        let (mut lo, mut hi) = (start, start);
        for k in start..end {
            if y[k] < y[lo] {
                lo = k;
            }
            if y[k] > y[hi] {
                hi = k;
            }
        }
        let (a, b) = (lo.min(hi), lo.max(hi));
        out.push((t[a], y[a]));
        if b != a {
            out.push((t[b], y[b]));
        }
    }
    out
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let margin = 0.05 * (hi - lo).max(0.1);
    (lo - margin, hi + margin)
}

/// One run: per wheel a panel of current (measured, simulated) above one of the error.
pub fn run_svg(run: &RunAnalysis) -> std::result::Result<String, String> {
    let mut svg = String::new();
    {
        let height = 360 * run.wheels.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (1000, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let panels = root.split_evenly((run.wheels.len().max(1), 1));
        for (w, area) in run.wheels.iter().zip(&panels) {
            let (top, bottom) = area.split_vertically(240);
            let caption = format!(
                "{} {}: current after alignment (lag {:.2} ms)",
                run.label,
                w.name,
                1e3 * run.lag_s
            );
            current_panel(&top, &caption, &w.aligned)?;
            error_panel(&bottom, &w.aligned)?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

fn time_range(a: &Aligned) -> std::ops::Range<f64> {
    let first = a.time_s.first().copied().unwrap_or(0.0);
    let last = a.time_s.last().copied().unwrap_or(1.0);
    first..last.max(first + 1e-3)
}

fn current_panel(area: &Area, caption: &str, a: &Aligned) -> std::result::Result<(), String> {
    let (lo, hi) = span(a.measured_a.iter().chain(&a.simulated_a).copied());
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(time_range(a), lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .y_desc("current (A)")
        .draw()
        .map_err(|e| e.to_string())?;
    for (name, values, colour) in [
        ("simulated", &a.simulated_a, SIMULATED),
        ("measured", &a.measured_a, MEASURED),
    ] {
        chart
            .draw_series(LineSeries::new(decimate(&a.time_s, values), &colour))
            .map_err(|e| e.to_string())?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

fn error_panel(area: &Area, a: &Aligned) -> std::result::Result<(), String> {
    let error: Vec<f64> = a
        .measured_a
        .iter()
        .zip(&a.simulated_a)
        .map(|(m, s)| m - s)
        .collect();
    let (lo, hi) = span(error.iter().copied());
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(time_range(a), lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("error (A)")
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(decimate(&a.time_s, &error), &BLACK))
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Absolute energy per run, simulated beside measured.
pub fn energy_svg(runs: &[RunAnalysis]) -> std::result::Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let top = runs
            .iter()
            .map(|r| {
                r.energy_j
                    .simulated
                    .absolute
                    .max(r.energy_j.measured.absolute)
            })
            .fold(0.0f64, f64::max)
            .max(1e-3);
        let n = runs.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption("Absolute energy per run", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..n as f64, 0.0..1.1 * top)
            .map_err(|e| e.to_string())?;
        // The x axis is categorical: no numeric labels, the run's label under each pair of bars.
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("energy (J)")
            .draw()
            .map_err(|e| e.to_string())?;
        let style = TextStyle::from(("sans-serif", 16).into_font()).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ),
        );
        for (k, r) in runs.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(k as f64 + 0.5, 0.0));
            root.draw(&Text::new(r.label.clone(), (x, y + 8), style.clone()))
                .map_err(|e| e.to_string())?;
        }
        for (name, offset, colour, pick) in [
            ("simulated", 0.1, SIMULATED, 0usize),
            ("measured", 0.5, MEASURED, 1usize),
        ] {
            chart
                .draw_series(runs.iter().enumerate().map(|(k, r)| {
                    let e = if pick == 0 {
                        r.energy_j.simulated.absolute
                    } else {
                        r.energy_j.measured.absolute
                    };
                    let x = k as f64 + offset;
                    Rectangle::new([(x, 0.0), (x + 0.4, e)], colour.filled())
                }))
                .map_err(|e| e.to_string())?
                .label(name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 15, y + 5)], colour.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}
