//! The RSS shield's marks on the top views of `ctrail run`
//! (`trajectory.svg`) and `ctrail replay` (`segment-<ego>.svg`): at every
//! step whose plan had an action vetoed (SPEC §11) a ring on the ego's
//! path where it planned that step, a filled square where every action
//! was vetoed (the plan was then `SLOWER`), and a compact label of what
//! was vetoed, in the run table's `ACTION:vehicle` form shortened to
//! initials (`LF:2 R:3`: `LANE_LEFT` and `FASTER` vetoed for vehicle 2,
//! `LANE_RIGHT` for vehicle 3). A label is written where the vetoes change
//! from the step before and where it fits; a vehicle a label names
//! carries its id (`#2`) where it was at the first such step. With the shield off there is nothing to mark.

use crate::svg::{Frame, Svg, Swatch};
use ctrail_core::shield::ShieldReport;
use ctrail_core::{Action, VehicleId};
use std::fmt::Write as _;

/// The marks' colour.
const VETO: &str = "#c51b7d";
/// The marks' outline where every action was vetoed.
const VETO_EDGE: &str = "#5c0a38";
/// Label rows under the path, px below the step.
const ROWS: [f64; 3] = [17.0, 28.0, 39.0];
/// A label's width per character, px (9.5 px text).
const CHAR_WIDTH: f64 = 5.8;

/// One step whose plan had at least one action vetoed.
#[derive(Clone, Copy, Debug)]
pub struct VetoMark<'a> {
    /// The step's index (0-based, as the logs number steps).
    pub step: usize,
    /// Where the ego planned the step (world or dataset metres).
    pub at: (f64, f64),
    /// What the shield decided.
    pub report: &'a ShieldReport,
}

/// The marks of a run: `path[k]` is where the ego planned step `k` (the
/// start, then its position after each step) and `reports` the steps'
/// shield reports in order (`None` with the shield off). Steps without a
/// veto give none.
#[must_use]
pub fn marks<'a>(
    path: &[(f64, f64)],
    reports: impl IntoIterator<Item = Option<&'a ShieldReport>>,
) -> Vec<VetoMark<'a>> {
    reports
        .into_iter()
        .zip(path)
        .enumerate()
        .filter_map(|(step, (report, &at))| {
            report
                .filter(|r| !r.vetoes.is_empty())
                .map(|report| VetoMark { step, at, report })
        })
        .collect()
}

/// An action's initial in the labels (SPEC §1's names: `L`, `I`, `R`, `F`,
/// `S`).
#[must_use]
pub const fn initial(action: Action) -> char {
    match action {
        Action::LaneLeft => 'L',
        Action::Idle => 'I',
        Action::LaneRight => 'R',
        Action::Faster => 'F',
        Action::Slower => 'S',
    }
}

/// The vehicles of a report, each with the initials of the actions vetoed
/// for it, in order of first appearance.
fn by_vehicle(report: &ShieldReport) -> Vec<(VehicleId, String)> {
    let mut groups: Vec<(VehicleId, String)> = Vec::new();
    for v in &report.vetoes {
        match groups.iter_mut().find(|(id, _)| *id == v.vehicle) {
            Some((_, initials)) => initials.push(initial(v.action)),
            None => groups.push((v.vehicle, initial(v.action).to_string())),
        }
    }
    groups
}

/// The label of a report's [`by_vehicle`] groups: `LF:2 R:3`.
fn label_of(groups: &[(VehicleId, String)]) -> String {
    let mut text = String::new();
    for (id, initials) in groups {
        if !text.is_empty() {
            text.push(' ');
        }
        let _ = write!(text, "{initials}:{id}");
    }
    text
}

/// Draws `marks` into `frame` (inside its clip group): the rings and
/// squares, the labels where they fit, and the id (`#7`) of each vehicle
/// a label names, once, where `locate(step, vehicle)` says that vehicle
/// was when the first step naming it was planned.
pub fn draw(
    svg: &mut Svg,
    frame: &Frame,
    marks: &[VetoMark],
    locate: impl Fn(usize, VehicleId) -> Option<(f64, f64)>,
) {
    // Each row's right end of the last label written in it, px.
    let mut row_end = [f64::NEG_INFINITY; ROWS.len()];
    let mut previous: Option<(usize, String)> = None;
    // Vehicles whose id is written already.
    let mut tagged: Vec<VehicleId> = Vec::new();
    for m in marks {
        let (u, v) = frame.px(m.at.0, m.at.1);
        let attrs = format!(r#"class="veto" data-step="{}""#, m.step);
        if m.report.all_vetoed {
            svg.rect(
                u - 5.0,
                v - 5.0,
                10.0,
                10.0,
                &format!(r#"fill="{VETO}" stroke="{VETO_EDGE}" stroke-width="1.2" {attrs}"#),
            );
        } else {
            svg.circle(
                (u, v),
                5.5,
                &format!(r#"fill="none" stroke="{VETO}" stroke-width="2" {attrs}"#),
            );
        }
        let groups = by_vehicle(m.report);
        let text = label_of(&groups);
        let repeated = previous
            .as_ref()
            .is_some_and(|(step, t)| step + 1 == m.step && *t == text);
        previous = Some((m.step, text.clone()));
        if repeated {
            continue;
        }
        let half = CHAR_WIDTH * text.chars().count() as f64 / 2.0;
        let Some(row) = row_end.iter().position(|end| *end + 4.0 < u - half) else {
            continue;
        };
        if let (Some(end), Some(dy)) = (row_end.get_mut(row), ROWS.get(row)) {
            *end = u + half;
            svg.text(
                (u, v + dy),
                9.5,
                "middle",
                &text,
                &format!(r#"fill="{VETO}" class="veto-label" data-step="{}""#, m.step),
            );
        }
        for &(id, _) in &groups {
            if tagged.contains(&id) {
                continue;
            }
            if let Some((x, y)) = locate(m.step, id) {
                tagged.push(id);
                let (a, b) = frame.px(x, y);
                svg.text(
                    (a, b - 7.0),
                    9.5,
                    "middle",
                    &format!("#{id}"),
                    &format!(r#"fill="{VETO}" font-weight="bold" class="veto-vehicle""#),
                );
            }
        }
    }
}

/// The legend entries of `marks`: none without a veto, the square's only
/// when a step had every action vetoed.
#[must_use]
pub fn legend_entries(marks: &[VetoMark]) -> Vec<(Swatch, String)> {
    let mut entries = Vec::new();
    if marks.is_empty() {
        return entries;
    }
    entries.push((
        Swatch::Line(format!(r#"stroke="{VETO}" stroke-width="2""#)),
        "RSS shield veto at the step (label: vetoed actions' initials:vehicle, #id at it)"
            .to_owned(),
    ));
    if marks.iter().any(|m| m.report.all_vetoed) {
        entries.push((
            Swatch::Box(format!(r#"fill="{VETO}" stroke="{VETO_EDGE}""#)),
            "every action vetoed (plan SLOWER)".to_owned(),
        ));
    }
    entries
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::rss::RssCheck;
    use ctrail_core::shield::{Veto, VetoReason};

    fn report(vetoes: &[(Action, VehicleId)], all_vetoed: bool) -> ShieldReport {
        let mut r = ShieldReport {
            vetoes: heapless::Vec::new(),
            all_vetoed,
        };
        for &(action, vehicle) in vetoes {
            let _ = r.vetoes.push(Veto {
                action,
                vehicle,
                reason: VetoReason::Creates,
                check: RssCheck {
                    gap_lon: 1.0,
                    d_lon: 2.0,
                    gap_lat: 0.0,
                    d_lat: 1.0,
                },
            });
        }
        r
    }

    #[test]
    fn labels_group_the_vetoed_actions_by_vehicle() {
        let r = report(
            &[
                (Action::LaneLeft, 2),
                (Action::LaneRight, 3),
                (Action::Faster, 2),
            ],
            false,
        );
        assert_eq!(label_of(&by_vehicle(&r)), "LF:2 R:3");
    }

    #[test]
    fn only_steps_with_a_veto_are_marked_at_their_planning_position() {
        let (none, some, all) = (
            report(&[], false),
            report(&[(Action::Faster, 5)], false),
            report(&[(Action::Idle, 1)], true),
        );
        let path = [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0), (30.0, 0.0)];
        let got = marks(&path, [None, Some(&none), Some(&some), Some(&all)]);
        let steps: Vec<(usize, (f64, f64))> = got.iter().map(|m| (m.step, m.at)).collect();
        assert_eq!(steps, [(2, (20.0, 0.0)), (3, (30.0, 0.0))]);
        assert_eq!(legend_entries(&got).len(), 2);
        assert!(legend_entries(&marks(&path, [None, Some(&none)])).is_empty());
    }

    #[test]
    fn a_step_with_every_action_vetoed_is_a_square_and_a_repeated_label_is_left_out() {
        let (some, all) = (
            report(&[(Action::Faster, 5)], false),
            report(&[(Action::Idle, 1)], true),
        );
        let path = [(0.0, 0.0), (50.0, 0.0), (100.0, 0.0), (150.0, 0.0)];
        let got = marks(&path, [Some(&some), Some(&some), Some(&all), Some(&some)]);
        let frame = Frame {
            left: 0.0,
            top: 0.0,
            width: 300.0,
            height: 100.0,
            x: (0.0, 150.0),
            y: (-10.0, 10.0),
            y_down: true,
            integer_x: false,
        };
        let mut svg = Svg::new(300.0, 100.0);
        draw(&mut svg, &frame, &got, |_, id| {
            (id == 5).then_some((10.0, 5.0))
        });
        let doc = svg.finish();
        let lines = |class: &str| -> Vec<&str> {
            doc.lines()
                .filter(|l| l.contains(&format!(r#"class="{class}""#)))
                .collect()
        };
        let shapes: Vec<bool> = lines("veto")
            .iter()
            .map(|l| l.starts_with("<rect"))
            .collect();
        assert_eq!(shapes, [false, false, true, false]);
        // Step 1 repeats step 0's label; step 3 follows another label.
        let labelled: Vec<&str> = lines("veto-label")
            .iter()
            .filter_map(|l| l.split("data-step=\"").nth(1)?.split('"').next())
            .collect();
        assert_eq!(labelled, ["0", "2", "3"]);
        assert!(doc.contains(">F:5</text>") && doc.contains(">I:1</text>"));
        // Vehicle 5's id once, where `locate` put it; vehicle 1 is nowhere.
        let tags = lines("veto-vehicle");
        assert_eq!(tags.len(), 1);
        assert!(tags[0].contains(">#5</text>") && tags[0].contains(r#"x="20.00""#));
    }
}
