//! The figures of `ctrail eval` (issue 11, item 8): success rates per
//! environment and method with their intervals (`eval.svg`), crash rate
//! and return against the budget `K` for C-TRAIL and plain UCB1 under
//! truthful and injected advice (`eval-budget.svg`), and `C_t` per step
//! under injection, mean and interval over seeds (`eval-trust.svg`, the
//! paper's trust figure).

use super::figures::{finish_with_legend, title};
use crate::svg::{Frame, Svg, Swatch, nice_ticks};
use ctrail_host::eval::{
    Advice, Cell, CellSummary, Environment, Evaluation, Method, SeedResult, world_model_name,
};
use ctrail_host::metrics::Estimate;

/// What a panel plots of a cell.
type Getter = fn(&CellSummary) -> Option<Estimate>;

/// A method's colour, by its place in [`Method::ALL`].
fn colour(m: Method) -> &'static str {
    const COLOURS: [&str; 8] = [
        "#8c564b", "#e377c2", "#7f7f7f", "#d62728", "#ff7f0e", "#1f77b4", "#17becf", "#2ca02c",
    ];
    Method::ALL
        .iter()
        .position(|x| *x == m)
        .and_then(|i| COLOURS.get(i))
        .copied()
        .unwrap_or("#333333")
}

/// A whisker from `lo` to `hi` (pixels) at `u`.
fn whisker(svg: &mut Svg, u: f64, lo: f64, hi: f64) {
    let attrs = r##"stroke="#111111" stroke-width="1.2""##;
    svg.line((u, lo), (u, hi), attrs);
    svg.line((u - 3.0, lo), (u + 3.0, lo), attrs);
    svg.line((u - 3.0, hi), (u + 3.0, hi), attrs);
}

/// The pixel rows of `e`'s mean and interval (scaled, clipped to
/// `[floor, ceil]`).
fn rows(frame: &Frame, e: Estimate, scale: f64, floor: f64, ceil: f64) -> (f64, f64, f64) {
    let y = |v: f64| frame.px(frame.x.0, (v * scale).clamp(floor, ceil)).1;
    (
        y(e.mean),
        y(e.mean - e.half_width),
        y(e.mean + e.half_width),
    )
}

/// A bar of `e` (scaled) from 0 between data columns `x`, its whisker the
/// interval; returns the bar's top centre, px.
fn bar(
    svg: &mut Svg,
    frame: &Frame,
    (x0, x1): (f64, f64),
    e: Estimate,
    scale: f64,
    fill: &str,
) -> (f64, f64) {
    let (u0, _) = frame.px(x0, 0.0);
    let (u1, base) = frame.px(x1, 0.0);
    let (mean, lo, hi) = rows(frame, e, scale, 0.0, frame.y.1);
    svg.rect(u0, mean, u1 - u0, base - mean, fill);
    let u = (u0 + u1) / 2.0;
    whisker(svg, u, lo, hi);
    (u, mean.min(hi))
}

/// `eval.svg`: for each environment a bar per method, SR (open loop)
/// above and SR_cl (closed loop) below, at the headline slice; whiskers are
/// the 95 % intervals over seeds.
#[must_use]
pub fn success_rates(eval: &Evaluation) -> String {
    let g = &eval.grid;
    let envs = g.environments.len().max(1) as f64;
    let (width, height) = (1040.0, 660.0);
    let mut svg = Svg::new(width, height);
    title(
        &mut svg,
        (70.0, 24.0),
        &format!("Success rates per environment, LLM {}", eval.backend),
        &format!(
            "{} seeds × {} episodes, K = {}; bars: mean over seeds, whiskers: 95 % interval",
            g.seeds,
            g.episodes,
            g.budgets.first().map_or("–".to_owned(), u32::to_string)
        ),
    );
    let panels: [(&str, Getter); 2] = [
        ("SR, open loop (%)", |c| c.sr),
        ("SR_cl, closed loop (%)", |c| c.success_rate),
    ];
    let n = g.methods.len().max(1) as f64;
    let slot = 0.8 / n;
    let mut last = None;
    for (p, (label, get)) in panels.iter().enumerate() {
        let frame = Frame {
            left: 70.0,
            top: 62.0 + p as f64 * 260.0,
            width: width - 100.0,
            height: 200.0,
            x: (0.0, envs),
            y: (0.0, 100.0),
            y_down: false,
            integer_x: true,
        };
        frame.grid(&mut svg);
        for (e, &env) in g.environments.iter().enumerate() {
            for (k, &method) in g.methods.iter().enumerate() {
                let Some(sr) = method
                    .applies_to(env)
                    .then(|| eval.summary(&g.headline(env, method)))
                    .flatten()
                    .and_then(get)
                else {
                    continue;
                };
                let x0 = e as f64 + 0.1 + k as f64 * slot;
                let fill = format!(r#"fill="{}""#, colour(method));
                bar(&mut svg, &frame, (x0, x0 + slot * 0.9), sr, 100.0, &fill);
            }
            let (u, _) = frame.px(e as f64 + 0.5, 0.0);
            svg.text(
                (u, frame.top + frame.height + 17.0),
                11.0,
                "middle",
                &env.name(),
                r##"fill="#333333""##,
            );
        }
        frame.y_axis(&mut svg, label);
        last = Some(frame);
    }
    let entries: Vec<(Swatch, String)> = g
        .methods
        .iter()
        .map(|&m| {
            (
                Swatch::Box(format!(r#"fill="{}""#, colour(m))),
                m.title().to_owned(),
            )
        })
        .collect();
    match last {
        Some(frame) => finish_with_legend(svg, &frame, width, &entries),
        None => svg.finish(),
    }
}

/// The series of [`budgets`]: C-TRAIL under truthful and injected advice,
/// and plain UCB1 (which asks no LLM: one series for both).
fn budget_series(eval: &Evaluation) -> Vec<(String, &'static str, &'static str, Cell)> {
    let g = &eval.grid;
    let Some(&env) = g.environments.first() else {
        return Vec::new();
    };
    let mut series = Vec::new();
    for (advice, dash) in [(Advice::Truthful, ""), (Advice::Injected, "6 4")] {
        if g.advice.contains(&advice) && g.methods.contains(&Method::CTrail) {
            let cell = Cell {
                advice: Some(advice),
                ..g.headline(env, Method::CTrail)
            };
            series.push((
                format!("C-TRAIL, {} advice", advice.name()),
                colour(Method::CTrail),
                dash,
                cell,
            ));
        }
    }
    if g.methods.contains(&Method::Ucb1) {
        series.push((
            "UCB1 MCTS (no LLM)".to_owned(),
            colour(Method::Ucb1),
            "",
            g.headline(env, Method::Ucb1),
        ));
    }
    series
}

/// `eval-budget.svg`: crash rate (left) and return (right) against `K` in
/// the grid's first environment, for C-TRAIL (truthful and injected
/// advice) and plain UCB1, at the headline advisor, world model and
/// shield; whiskers are the 95 % intervals over seeds.
#[must_use]
pub fn budgets(eval: &Evaluation) -> String {
    let g = &eval.grid;
    let env = g
        .environments
        .first()
        .copied()
        .unwrap_or(Environment::HighD);
    let (width, height) = (1040.0, 460.0);
    let mut svg = Svg::new(width, height);
    title(
        &mut svg,
        (70.0, 24.0),
        &format!("Crash rate and return against the budget K, {}", env.name()),
        &format!(
            "{} seeds × {} episodes per point; points: mean over seeds, whiskers: 95 % interval",
            g.seeds, g.episodes
        ),
    );
    let mut budgets = g.budgets.clone();
    budgets.sort_unstable();
    let (lo, hi) = match (budgets.first(), budgets.last()) {
        (Some(&a), Some(&b)) if b > a => (f64::from(a), f64::from(b)),
        (Some(&a), _) => (f64::from(a) - 1.0, f64::from(a) + 1.0),
        _ => (0.0, 1.0),
    };
    let series = budget_series(eval);
    let returns: Vec<f64> = series
        .iter()
        .flat_map(|(_, _, _, cell)| {
            budgets.iter().filter_map(move |&k| {
                eval.summary(&Cell {
                    budget: Some(k),
                    ..*cell
                })
                .and_then(|c| c.total_reward)
                .map(|e| e.mean + e.half_width)
            })
        })
        .collect();
    let top_return = returns.iter().copied().fold(1.0, f64::max).ceil();
    let panels: [(&str, Getter, f64, f64); 2] = [
        ("crash rate (%)", |c| c.crash_rate, 100.0, 100.0),
        ("return", |c| c.total_reward, 1.0, top_return),
    ];
    let pad = (hi - lo) * 0.05;
    let panel_width = (width - 160.0) / 2.0;
    let mut last = None;
    for (p, (label, get, scale, top)) in panels.iter().enumerate() {
        let frame = Frame {
            left: 70.0 + p as f64 * (panel_width + 70.0),
            top: 62.0,
            width: panel_width,
            height: 280.0,
            x: (lo - pad, hi + pad),
            y: (0.0, *top),
            y_down: false,
            integer_x: true,
        };
        frame.grid(&mut svg);
        for (_, stroke, dash, cell) in &series {
            let mut points = Vec::new();
            for &k in &budgets {
                let Some(e) = eval
                    .summary(&Cell {
                        budget: Some(k),
                        ..*cell
                    })
                    .and_then(get)
                else {
                    continue;
                };
                let (u, _) = frame.px(f64::from(k), 0.0);
                let (mean, low, high) = rows(&frame, e, *scale, 0.0, *top);
                whisker(&mut svg, u, low, high);
                points.push((u, mean));
            }
            svg.polyline(
                &points,
                &format!(r#"stroke="{stroke}" stroke-width="2" stroke-dasharray="{dash}""#),
            );
            for p in &points {
                svg.circle(*p, 3.5, &format!(r#"fill="{stroke}""#));
            }
        }
        frame.axes(&mut svg, "simulations per cycle K", label);
        last = Some(frame);
    }
    let entries: Vec<(Swatch, String)> = series
        .iter()
        .map(|(name, stroke, dash, _)| {
            (
                Swatch::Line(format!(
                    r#"stroke="{stroke}" stroke-width="2" stroke-dasharray="{dash}""#
                )),
                name.clone(),
            )
        })
        .collect();
    match last {
        Some(frame) => finish_with_legend(svg, &frame, width, &entries),
        None => svg.finish(),
    }
}

/// `eval-trust.svg`: `C_t` per step for C-TRAIL in the grid's first
/// environment at the headline budget, advisor, world model and shield,
/// with injected advice (and truthful beside it when the grid has both):
/// the mean over seeds as a line, the 95 % interval as a band; the
/// injection starts at step 4.
#[must_use]
pub fn trust(eval: &Evaluation) -> String {
    let g = &eval.grid;
    let env = g
        .environments
        .first()
        .copied()
        .unwrap_or(Environment::HighD);
    let (width, height) = (1040.0, 440.0);
    let mut svg = Svg::new(width, height);
    title(
        &mut svg,
        (70.0, 24.0),
        &format!("C-TRAIL's trust C_t per step, {}", env.name()),
        &format!(
            "K = {}, {} seeds × {} episodes; line: mean over seeds, band: 95 % interval; 40 % of relations injected from step 4",
            g.budgets.first().map_or("–".to_owned(), u32::to_string),
            g.seeds,
            g.episodes
        ),
    );
    let series: Vec<(Advice, &str)> =
        [(Advice::Injected, "#d62728"), (Advice::Truthful, "#1f77b4")]
            .into_iter()
            .filter(|(a, _)| g.advice.contains(a))
            .collect();
    let courses: Vec<(Advice, &str, Vec<Option<Estimate>>)> = series
        .iter()
        .filter_map(|&(advice, stroke)| {
            let cell = Cell {
                advice: Some(advice),
                ..g.headline(env, Method::CTrail)
            };
            eval.summary(&cell)
                .map(|c| (advice, stroke, c.trust.clone()))
        })
        .collect();
    let steps = courses.iter().map(|c| c.2.len()).max().unwrap_or(0).max(2);
    let frame = Frame {
        left: 70.0,
        top: 62.0,
        width: width - 100.0,
        height: 260.0,
        x: (1.0, steps as f64),
        y: (0.0, 1.0),
        y_down: false,
        integer_x: true,
    };
    frame.grid(&mut svg);
    let (u4, _) = frame.px(4.0, 0.0);
    svg.line(
        (u4, frame.top),
        (u4, frame.top + frame.height),
        r##"stroke="#888888" stroke-dasharray="5 4""##,
    );
    for (_, stroke, course) in &courses {
        let at =
            |k: usize, e: &Estimate, d: f64| frame.px((k + 1) as f64, (e.mean + d).clamp(0.0, 1.0));
        let upper: Vec<(f64, f64)> = course
            .iter()
            .enumerate()
            .filter_map(|(k, e)| e.map(|e| at(k, &e, e.half_width)))
            .collect();
        let lower: Vec<(f64, f64)> = course
            .iter()
            .enumerate()
            .rev()
            .filter_map(|(k, e)| e.map(|e| at(k, &e, -e.half_width)))
            .collect();
        let band: Vec<(f64, f64)> = upper.into_iter().chain(lower).collect();
        svg.polygon(
            &band,
            &format!(r#"fill="{stroke}" fill-opacity="0.18" stroke="none""#),
        );
        let line: Vec<(f64, f64)> = course
            .iter()
            .enumerate()
            .filter_map(|(k, e)| e.map(|e| at(k, &e, 0.0)))
            .collect();
        svg.polyline(&line, &format!(r#"stroke="{stroke}" stroke-width="2""#));
    }
    frame.axes(&mut svg, "step", "C_t");
    let entries: Vec<(Swatch, String)> = courses
        .iter()
        .map(|(advice, stroke, _)| {
            (
                Swatch::Line(format!(r#"stroke="{stroke}" stroke-width="2""#)),
                format!("{} advice", advice.name()),
            )
        })
        .chain(std::iter::once((
            Swatch::Line(r##"stroke="#888888" stroke-dasharray="5 4""##.to_owned()),
            "injection starts (step 4)".to_owned(),
        )))
        .collect();
    finish_with_legend(svg, &frame, width, &entries)
}

/// A cell with the shield on and the same cell with it off, both run.
#[derive(Clone, Copy, Debug)]
pub struct ShieldPair<'a> {
    /// Shield on.
    pub on: &'a CellSummary,
    /// Shield off.
    pub off: &'a CellSummary,
}

/// Every pair of cells of `eval` that differ only in the shield, in grid
/// order.
#[must_use]
pub fn shield_pairs(eval: &Evaluation) -> Vec<ShieldPair<'_>> {
    eval.cells
        .iter()
        .filter(|c| c.cell.shield == Some(true))
        .filter_map(|on| {
            let off = eval.summary(&Cell {
                shield: Some(false),
                ..on.cell
            })?;
            Some(ShieldPair { on, off })
        })
        .collect()
}

/// A pair's label, a line each: environment, method and budget, the
/// advice and whatever else the grid varies.
fn pair_label(eval: &Evaluation, c: &Cell) -> [String; 3] {
    let g = &eval.grid;
    let mut advice = match (c.advice, c.advisor) {
        (Some(a), Some(k)) => format!("{} ({})", a.name(), k.name()),
        (Some(a), None) => a.name().to_owned(),
        _ => "no LLM".to_owned(),
    };
    if g.world_models.len() > 1
        && let Some(w) = c.world_model
    {
        advice.push_str(&format!(", {}", world_model_name(w)));
    }
    if let Some(a) = c.aggressive {
        advice.push_str(&format!(", {:.0} % aggr.", a * 100.0));
    }
    [
        c.environment.name(),
        match c.budget {
            Some(k) => format!("{}, K = {k}", c.method.title()),
            None => c.method.title().to_owned(),
        },
        advice,
    ]
}

/// A panel of [`shield`]: its title, what it reads of a cell, the scale
/// of the values and the decimals of their labels.
type ShieldPanel = (
    &'static str,
    fn(&Evaluation, &CellSummary) -> Option<Estimate>,
    f64,
    usize,
);

/// The panels of [`shield`]: crash rate (the summaries' estimate), crashes
/// the ego caused and vetoes per episode (each seed's, estimated over
/// seeds as the summaries estimate theirs).
const SHIELD_PANELS: [ShieldPanel; 3] = [
    ("crash rate (%)", |_, c| c.crash_rate, 100.0, 0),
    (
        "at-fault crashes per episode",
        |e, c| e.estimate(&c.cell, SeedResult::at_fault_per_episode),
        1.0,
        2,
    ),
    (
        "vetoes per episode",
        |e, c| e.estimate(&c.cell, SeedResult::vetoes_per_episode),
        1.0,
        1,
    ),
];

/// The smallest round value (a tick [`nice_ticks`] would place) at or
/// above `top`, for a panel's `y` range; 1 for nothing above 0.
fn round_up(top: f64) -> f64 {
    let ticks = nice_ticks(0.0, top, 4.0);
    match ticks.as_slice() {
        [a, b, ..] if top > 0.0 => (top / (b - a)).ceil() * (b - a),
        _ => 1.0,
    }
}

/// The shield's colours: on, off.
const SHIELD_COLOURS: [&str; 2] = ["#1f77b4", "#aec7e8"];

/// `eval-shield.svg`: for every pair of cells that differ only in the
/// RSS shield ([`shield_pairs`]), shield on beside shield off: crash rate,
/// at-fault crashes and vetoes per episode, each the mean over seeds with
/// its 95 % interval and its value written above; `None` when the grid has
/// no such pair.
#[must_use]
pub fn shield(eval: &Evaluation) -> Option<String> {
    let pairs = shield_pairs(eval);
    if pairs.is_empty() {
        return None;
    }
    let g = &eval.grid;
    let n = pairs.len() as f64;
    let width = (170.0 + n * 150.0).max(1040.0);
    let panel_height = 170.0;
    let step = panel_height + 100.0;
    let height = 62.0 + step * (SHIELD_PANELS.len() as f64 - 1.0) + panel_height + 90.0;
    let mut svg = Svg::new(width, height);
    title(
        &mut svg,
        (70.0, 24.0),
        &format!("The RSS shield on and off, LLM {}", eval.backend),
        &format!(
            "{} seeds × {} episodes per cell; bars: mean over seeds, whiskers: 95 % interval",
            g.seeds, g.episodes
        ),
    );
    let mut last = None;
    for (p, (label, get, scale, digits)) in SHIELD_PANELS.iter().enumerate() {
        let values: Vec<[Option<Estimate>; 2]> = pairs
            .iter()
            .map(|pair| [get(eval, pair.on), get(eval, pair.off)])
            .collect();
        let top = values
            .iter()
            .flatten()
            .flatten()
            .map(|e| (e.mean + e.half_width) * scale)
            .fold(0.0, f64::max);
        let top = round_up(top * 1.1);
        // Rates never above 100 %.
        let top = if *scale == 100.0 { top.min(100.0) } else { top };
        let frame = Frame {
            left: 70.0,
            top: 62.0 + p as f64 * step,
            width: width - 100.0,
            height: panel_height,
            x: (0.0, n),
            y: (0.0, top),
            y_down: false,
            integer_x: true,
        };
        frame.grid(&mut svg);
        for (k, (pair, pair_values)) in pairs.iter().zip(&values).enumerate() {
            for (s, (value, fill)) in pair_values.iter().zip(SHIELD_COLOURS).enumerate() {
                let x0 = k as f64 + 0.15 + s as f64 * 0.35;
                let (at, text) = match value {
                    Some(e) => {
                        let attrs =
                            format!(r##"fill="{fill}" stroke="#555555" stroke-width="0.5""##);
                        let (u, v) = bar(&mut svg, &frame, (x0, x0 + 0.33), *e, *scale, &attrs);
                        ((u, v - 4.0), format!("{:.digits$}", e.mean * scale))
                    }
                    None => {
                        let (u, v) = frame.px(x0 + 0.165, 0.0);
                        ((u, v - 4.0), "–".to_owned())
                    }
                };
                svg.text(
                    at,
                    10.0,
                    "middle",
                    &text,
                    &format!(
                        r##"fill="#222222" class="shield-value" data-pair="{k}" data-shield="{}""##,
                        if s == 0 { "on" } else { "off" }
                    ),
                );
            }
            let (u, _) = frame.px(k as f64 + 0.5, 0.0);
            for (line, t) in pair_label(eval, &pair.on.cell).iter().enumerate() {
                svg.text(
                    (u, frame.top + frame.height + 16.0 + line as f64 * 13.0),
                    10.5,
                    "middle",
                    t,
                    r##"fill="#333333""##,
                );
            }
        }
        frame.y_axis(&mut svg, label);
        last = Some(frame);
    }
    let entries: Vec<(Swatch, String)> = ["shield on", "shield off"]
        .iter()
        .zip(SHIELD_COLOURS)
        .map(|(name, fill)| {
            (
                Swatch::Box(format!(r##"fill="{fill}" stroke="#555555""##)),
                (*name).to_owned(),
            )
        })
        .collect();
    last.map(|frame| finish_with_legend(svg, &frame, width, &entries))
}
