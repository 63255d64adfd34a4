//! Drawing a [`View`]: a header (rig, motors, recording, HIL run), a current chart per wheel,
//! the wheel table, tick timing and links, the latest note and the help bar. Pure: the same view
//! and size give the same buffer, which the layout tests assert.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{
    Axis, Block, Cell, Chart, Dataset, GraphType, LegendPosition, Paragraph, Row, Table, Widget,
};

use crate::update::Motors;
use crate::view::{View, WheelView};

/// What the screen adds to the view: the time window, paused or not.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ui {
    /// Width of the charts' time window, s.
    pub window_s: f64,
    /// The display is frozen (the run goes on).
    pub paused: bool,
}

impl Default for Ui {
    fn default() -> Ui {
        Ui {
            window_s: 10.0,
            paused: false,
        }
    }
}

/// The keys, as the help bar lists them.
pub const HELP: [(&str, &str); 8] = [
    ("r", "record"),
    ("m", "mark"),
    ("h", "HIL run"),
    ("d", "drive"),
    ("s/Esc", "stop all"),
    ("+/-", "zoom"),
    ("p", "pause"),
    ("q", "quit"),
];

/// Draw `view` into `area` of `buf`.
pub fn draw(view: &View, ui: &Ui, area: Rect, buf: &mut Buffer) {
    let n = view.wheels.len().max(1) as u16;
    let modules = view.status.links.len() as u16;
    let table_h = n + 3;
    let status_h = (modules + 3).max(6);
    let [header, charts, table, status, note, help] = Layout::vertical([
        Constraint::Length(3),
        Constraint::Min(5),
        Constraint::Length(table_h),
        Constraint::Length(status_h),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    draw_header(view, ui, header, buf);
    draw_charts(view, ui, charts, buf);
    draw_wheel_table(view, table, buf);
    let timing_w = if area.width >= 120 { 34 } else { 26 };
    let [timing, links] =
        Layout::horizontal([Constraint::Length(timing_w), Constraint::Min(20)]).areas(status);
    draw_timing(view, timing, buf);
    draw_links(view, links, buf);
    let last = view.notes.back().map_or("", String::as_str);
    Paragraph::new(Line::from(vec![
        Span::styled("» ", Style::new().fg(Color::DarkGray)),
        Span::raw(last),
    ]))
    .render(note, buf);
    draw_help(view, help, buf);
}

fn draw_header(view: &View, ui: &Ui, area: Rect, buf: &mut Buffer) {
    let st = &view.status;
    let motors = match &st.motors {
        Motors::Stopped => Span::styled("motors stopped", Style::new().fg(Color::Green)),
        Motors::Driving => Span::styled("driving the profile", Style::new().fg(Color::Yellow)),
        Motors::Unknown => Span::raw("motors as the recording commands"),
        Motors::Hil { .. } => Span::styled("HIL run", Style::new().fg(Color::Yellow)),
    };
    let mut first = vec![
        Span::styled(
            format!("rig tui · {}", view.rig_name),
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!(" · t {:.1} s · tick {} · ", st.t_s, st.tick)),
        motors,
    ];
    if let Some(socket) = &view.attached {
        first.push(Span::raw(format!(" · watching {socket} (read-only)")));
    }
    if ui.paused {
        first.push(Span::styled(
            " · PAUSED",
            Style::new().fg(Color::Black).bg(Color::Yellow),
        ));
    }
    if let Some(cause) = &view.ended {
        first.push(Span::styled(
            format!(" · ended: {cause}"),
            Style::new().fg(Color::Red),
        ));
    }
    let rec = &view.recording;
    let second = match &rec.file {
        Some(file) => {
            let size = rec
                .bytes
                .map_or_else(String::new, |b| format!(" · {}", size_text(b)));
            let size = match rec.rotations {
                0 => size,
                n => format!("{size} · file {} (rotated)", n + 1),
            };
            Line::from(vec![
                Span::styled("● REC ", Style::new().fg(Color::Red)),
                Span::raw(format!(
                    "{}{size} · {:.1} s",
                    file.display(),
                    (st.t_s - rec.since_s).max(0.0)
                )),
            ])
        }
        None => Line::from(vec![
            Span::styled("○ not recording", Style::new().fg(Color::DarkGray)),
            Span::raw(match &rec.last {
                Some(last) => format!(" · last: {last}"),
                None if view.attached.is_none() => " · r starts a recording".to_string(),
                None => String::new(),
            }),
        ]),
    };
    let third = match (&st.motors, view.hil_progress()) {
        (
            Motors::Hil {
                origin, current, ..
            },
            Some((left_s, done)),
        ) => {
            let mut spans = vec![
                Span::styled("HIL ", Style::new().fg(Color::Yellow)),
                Span::raw(format!(
                    "{origin} · {current} · {left_s:.1} s left · {:.0} %",
                    done * 100.0
                )),
            ];
            spans.extend(limit_spans(view));
            Line::from(spans)
        }
        _ => match &view.hil_ready {
            Some(h) => Line::from(format!("HIL: h runs {h}")),
            None if view.attached.is_some() => Line::from(""),
            None => Line::from("HIL: no model for this rig (give --model)"),
        },
    };
    Paragraph::new(vec![Line::from(first), second, third]).render(area, buf);
}

/// ` · mean error ≤ 15 %: PASS` per limit.
fn limit_spans(view: &View) -> Vec<Span<'static>> {
    let Some(limit) = view.limit_mean_error_pct else {
        return Vec::new();
    };
    let worst = view
        .wheels
        .iter()
        .filter_map(|w| w.stats.mean_error_pct())
        .fold(None, |m: Option<f64>, e| {
            Some(m.map_or(e, |m| m.max(e.abs())))
        });
    match worst {
        Some(e) if e.abs() <= limit => vec![Span::styled(
            format!(" · mean error {e:.1} % ≤ {limit} %: PASS"),
            Style::new().fg(Color::Green),
        )],
        Some(e) => vec![Span::styled(
            format!(" · mean error {e:.1} % > {limit} %: FAIL"),
            Style::new().fg(Color::Red),
        )],
        None => Vec::new(),
    }
}

fn size_text(bytes: u64) -> String {
    if bytes >= 1_000_000 {
        format!("{:.1} MB", bytes as f64 / 1e6)
    } else {
        format!("{:.0} kB", bytes as f64 / 1e3)
    }
}

fn draw_charts(view: &View, ui: &Ui, area: Rect, buf: &mut Buffer) {
    let n = view.wheels.len();
    if n == 0 {
        return;
    }
    // Two rows of charts for three or four wheels when there is room, else one row.
    let rows = if n > 2 && area.height >= 16 { 2 } else { 1 };
    let per_row = n.div_ceil(rows);
    let row_areas = Layout::vertical(vec![Constraint::Ratio(1, rows as u32); rows]).split(area);
    let end_s = view.status.t_s.max(
        view.wheels
            .iter()
            .filter_map(|w| w.measured.back().map(|p| p.0))
            .fold(0.0, f64::max),
    );
    let start_s = (end_s - ui.window_s).max(0.0);
    let end_s = start_s + ui.window_s;
    for (r, row) in row_areas.iter().enumerate() {
        let cols =
            Layout::horizontal(vec![Constraint::Ratio(1, per_row as u32); per_row]).split(*row);
        for (c, cell) in cols.iter().enumerate() {
            if let Some(w) = view.wheels.get(r * per_row + c) {
                draw_chart(w, view.lag_s, start_s, end_s, *cell, buf);
            }
        }
    }
}

/// A chart point: time s, current A.
type Point = (f64, f64);

/// At most two points (the lowest and the highest) per half column of the chart: what a braille
/// chart can show anyway, at a cost that does not grow with the window.
fn decimate(
    points: &std::collections::VecDeque<(f64, f64)>,
    start_s: f64,
    end_s: f64,
    columns: u16,
) -> Vec<(f64, f64)> {
    let buckets = (columns.max(1) as usize) * 2;
    let width_s = (end_s - start_s) / buckets as f64;
    let first = points.partition_point(|p| p.0 < start_s);
    let mut out = Vec::with_capacity(buckets * 2);
    // The open bucket: its number, its lowest and its highest point.
    let mut current: Option<(usize, Point, Point)> = None;
    for &(t, a) in points.range(first..) {
        let b = (((t - start_s) / width_s) as usize).min(buckets - 1);
        match &mut current {
            Some((cb, lo, hi)) if *cb == b => {
                if a < lo.1 {
                    *lo = (t, a);
                }
                if a > hi.1 {
                    *hi = (t, a);
                }
            }
            _ => {
                if let Some((_, lo, hi)) = current.take() {
                    push_pair(&mut out, lo, hi);
                }
                current = Some((b, (t, a), (t, a)));
            }
        }
    }
    if let Some((_, lo, hi)) = current {
        push_pair(&mut out, lo, hi);
    }
    out
}

fn push_pair(out: &mut Vec<Point>, lo: Point, hi: Point) {
    if lo.0 <= hi.0 {
        out.push(lo);
        if hi != lo {
            out.push(hi);
        }
    } else {
        out.push(hi);
        out.push(lo);
    }
}

fn draw_chart(
    w: &WheelView,
    lag_s: Option<f64>,
    start_s: f64,
    end_s: f64,
    area: Rect,
    buf: &mut Buffer,
) {
    let columns = area.width.saturating_sub(8);
    let measured = decimate(&w.measured, start_s, end_s, columns);
    let simulated = decimate(&w.simulated, start_s, end_s, columns);
    let difference = decimate(&w.difference, start_s, end_s, columns);
    let (mut lo, mut hi) = [&measured, &simulated, &difference]
        .iter()
        .flat_map(|d| d.iter())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    if !lo.is_finite() {
        (lo, hi) = (-0.1, 0.1);
    }
    // A little room above and below, and never less than ±0.05 A around the data.
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo) * 1.1).max(0.05);
    let (lo, hi) = (mid - half, mid + half);
    let mut datasets = vec![Dataset::default()
        .name("measured")
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(Color::Cyan))
        .data(&measured)];
    if !simulated.is_empty() {
        datasets.push(
            Dataset::default()
                .name("simulated")
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(Color::Yellow))
                .data(&simulated),
        );
        // The difference is aligned by the live lag once it is found.
        let name = match lag_s {
            Some(lag) => format!("difference, lag {:.1} ms", lag * 1e3),
            None => "difference".to_string(),
        };
        datasets.push(
            Dataset::default()
                .name(name)
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(Color::Magenta))
                .data(&difference),
        );
    }
    let legend = (area.height >= 14 && area.width >= 50).then_some(LegendPosition::TopRight);
    Chart::new(datasets)
        .block(Block::bordered().title(format!(" wheel {} current ", w.n)))
        .legend_position(legend)
        // Room for "difference, lag 7.5 ms" on a chart as wide as half a 160-column screen.
        .hidden_legend_constraints((Constraint::Ratio(2, 5), Constraint::Ratio(1, 3)))
        .x_axis(
            Axis::default()
                .title("t s")
                .bounds([start_s, end_s])
                .labels([format!("{start_s:.0}"), format!("{end_s:.0}")]),
        )
        .y_axis(
            Axis::default()
                .title("A")
                .bounds([lo, hi])
                .labels([format!("{lo:.2}"), format!("{hi:.2}")]),
        )
        .render(area, buf);
}

fn draw_wheel_table(view: &View, area: Rect, buf: &mut Buffer) {
    let wide = area.width >= 100;
    let mut header = vec![
        "wheel", "last A", "mean A", "peak A", "energy J", "error %", "limit",
    ];
    if wide {
        header.insert(5, "samples");
    }
    let rows = view.wheels.iter().map(|w| {
        let s = &w.stats;
        let opt =
            |v: Option<f64>, p: usize| v.map_or_else(|| "—".to_string(), |v| format!("{v:+.p$}"));
        let limit = match w.max_current_a {
            Some(max) if s.peak_a.abs() > max => {
                Cell::from(format!("{max} A FAIL")).style(Style::new().fg(Color::Red))
            }
            Some(max) => Cell::from(format!("{max} A ok")).style(Style::new().fg(Color::Green)),
            None => Cell::from("none"),
        };
        let mut cells = vec![
            Cell::from(format!("{}", w.n)),
            Cell::from(opt(s.last_a, 3)),
            Cell::from(opt(s.mean_a(), 3)),
            Cell::from(if s.count > 0 {
                format!("{:+.3}", s.peak_a)
            } else {
                "—".into()
            }),
            Cell::from(if view.supply_v > 0.0 {
                format!("{:.2}", s.energy_j)
            } else {
                "—".into()
            }),
            Cell::from(opt(s.mean_error_pct(), 1)),
            limit,
        ];
        if wide {
            cells.insert(5, Cell::from(s.count.to_string()));
        }
        Row::new(cells)
    });
    let widths = if wide {
        vec![
            Constraint::Length(6),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(10),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Min(10),
        ]
    } else {
        vec![
            Constraint::Length(6),
            Constraint::Length(8),
            Constraint::Length(8),
            Constraint::Length(8),
            Constraint::Length(9),
            Constraint::Length(8),
            Constraint::Min(8),
        ]
    };
    Table::new(rows, widths)
        .header(Row::new(header).style(Style::new().add_modifier(Modifier::BOLD)))
        .block(Block::bordered().title(" wheels (since the recording started) "))
        .render(area, buf);
}

fn us_text(us: f64) -> String {
    if us >= 1000.0 {
        format!("{:.2} ms", us / 1000.0)
    } else {
        format!("{us:.0} µs")
    }
}

fn draw_timing(view: &View, area: Rect, buf: &mut Buffer) {
    let t = &view.status.timing;
    let opt = |v: Option<f64>| v.map_or_else(|| "—".to_string(), us_text);
    let mut lines = vec![
        Line::from(format!("p50 {}  p99 {}", opt(t.p50_us), us_text(t.p99_us))),
        Line::from(format!("max {}", opt(t.max_us))),
        Line::from(format!(
            "missed {}  overruns {}",
            t.missed,
            t.overruns.map_or_else(|| "—".into(), |o| o.to_string())
        )),
        Line::from(format!("dropped {} samples", view.status.dropped)),
    ];
    if view.status.chunks_dropped > 0 {
        lines.push(Line::from(format!(
            "screen behind: {} chunks",
            view.status.chunks_dropped
        )));
    }
    Paragraph::new(lines)
        .block(Block::bordered().title(match view.attached {
            // The stream does not say the tick period.
            Some(_) => " tick lateness ".to_string(),
            None => format!(" tick lateness ({} ms) ", view.period_s * 1e3),
        }))
        .render(area, buf);
}

fn draw_links(view: &View, area: Rect, buf: &mut Buffer) {
    let wide = area.width >= 80;
    let mut header = vec!["module", "frames/s", "crc", "gaps", "seen", "drift"];
    if wide {
        header.extend(["offset", "rtt"]);
    }
    let now = view.status.t_s;
    let rows = view.status.links.iter().enumerate().map(|(i, l)| {
        let rate = view.link_rates.get(i).cloned().unwrap_or_default();
        let seen = rate.last_seen_s.map_or_else(
            || "never".to_string(),
            |t| format!("{:.1} s", (now - t).max(0.0)),
        );
        let (drift, offset, rtt) = match &l.clock {
            Some(c) if c.drift_fitted => (
                format!("{:+.1} ppm", c.drift_ppm),
                format!("{:+.0} µs", c.offset_us),
                format!("{} µs", c.rtt_p50_us),
            ),
            Some(c) => (
                "fitting".to_string(),
                format!("{:+.0} µs", c.offset_us),
                format!("{} µs", c.rtt_p50_us),
            ),
            None => ("—".to_string(), "—".to_string(), "—".to_string()),
        };
        let mut cells = vec![
            l.name.clone(),
            format!("{:.0}", rate.frames_per_s),
            l.health.crc_errors.to_string(),
            l.health.dropped.to_string(),
            seen,
            drift,
        ];
        if wide {
            cells.extend([offset, rtt]);
        }
        Row::new(cells)
    });
    let mut widths = vec![
        Constraint::Length(8),
        Constraint::Length(8),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Length(7),
        Constraint::Length(11),
    ];
    if wide {
        widths.extend([Constraint::Length(16), Constraint::Length(8)]);
    }
    Table::new(rows, widths)
        .header(Row::new(header).style(Style::new().add_modifier(Modifier::BOLD)))
        .block(Block::bordered().title(" links "))
        .render(area, buf);
}

fn draw_help(view: &View, area: Rect, buf: &mut Buffer) {
    let mut spans = Vec::new();
    for (key, what) in HELP {
        let read_only = view.attached.is_some() && !matches!(key, "+/-" | "p" | "q");
        let style = if read_only {
            Style::new().fg(Color::DarkGray)
        } else {
            Style::new().fg(Color::Cyan).add_modifier(Modifier::BOLD)
        };
        if !spans.is_empty() {
            spans.push(Span::raw("  "));
        }
        spans.push(Span::styled(key, style));
        spans.push(Span::raw(format!(" {what}")));
    }
    Paragraph::new(Line::from(spans)).render(area, buf);
}
