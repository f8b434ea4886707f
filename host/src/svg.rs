//! A small hand-written SVG writer for ctrail's figures: shapes, text, a
//! plot frame mapping data to pixels, axes with round ticks, a legend.
//!
//! Written by hand rather than with a plotting crate: the figures need a
//! dozen primitives, and plain SVG text needs no fonts or system libraries.
//! Coordinates are pixels with `y` down; numbers are written with two
//! decimals, which is finer than any screen shows.

use std::fmt::Write;

/// Font stack of every text.
const FONT: &str = "DejaVu Sans, Helvetica, Arial, sans-serif";

/// An SVG document being written.
#[derive(Debug)]
pub struct Svg {
    width: f64,
    height: f64,
    defs: String,
    body: String,
    clips: u32,
}

impl Svg {
    /// An empty white canvas of `width × height` pixels.
    #[must_use]
    pub fn new(width: f64, height: f64) -> Self {
        let mut svg = Svg {
            width,
            height,
            defs: String::new(),
            body: String::new(),
            clips: 0,
        };
        svg.rect(0.0, 0.0, width, height, r##"fill="#ffffff""##);
        svg
    }

    /// A rectangle; `attrs` are raw SVG attributes (`fill="…" stroke="…"`).
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}" {attrs}/>"#
        );
    }

    /// A straight line.
    pub fn line(&mut self, from: (f64, f64), to: (f64, f64), attrs: &str) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" {attrs}/>"#,
            from.0, from.1, to.0, to.1
        );
    }

    /// An open polyline through `points` (nothing for fewer than two).
    pub fn polyline(&mut self, points: &[(f64, f64)], attrs: &str) {
        if points.len() >= 2 {
            let _ = writeln!(
                self.body,
                r#"<polyline points="{}" fill="none" {attrs}/>"#,
                point_list(points)
            );
        }
    }

    /// A closed polygon through `points` (nothing for fewer than three).
    pub fn polygon(&mut self, points: &[(f64, f64)], attrs: &str) {
        if points.len() >= 3 {
            let _ = writeln!(
                self.body,
                r#"<polygon points="{}" {attrs}/>"#,
                point_list(points)
            );
        }
    }

    /// A circle.
    pub fn circle(&mut self, centre: (f64, f64), r: f64, attrs: &str) {
        let _ = writeln!(
            self.body,
            r#"<circle cx="{:.2}" cy="{:.2}" r="{r:.2}" {attrs}/>"#,
            centre.0, centre.1
        );
    }

    /// Text at `(x, y)` (the baseline), `size` pixels high, anchored
    /// `start`, `middle` or `end`; `attrs` may add `fill`, `font-weight`,
    /// `transform`.
    pub fn text(&mut self, at: (f64, f64), size: f64, anchor: &str, text: &str, attrs: &str) {
        let _ = writeln!(
            self.body,
            r#"<text x="{:.2}" y="{:.2}" font-family="{FONT}" font-size="{size:.1}" text-anchor="{anchor}" {attrs}>{}</text>"#,
            at.0,
            at.1,
            escape(text)
        );
    }

    /// Opens a group whose content is clipped to a rectangle; close it with
    /// [`Svg::end_group`].
    pub fn begin_clip(&mut self, x: f64, y: f64, w: f64, h: f64) {
        self.clips += 1;
        let id = format!("clip{}", self.clips);
        let _ = writeln!(
            self.defs,
            r#"<clipPath id="{id}"><rect x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}"/></clipPath>"#
        );
        let _ = writeln!(self.body, r#"<g clip-path="url(#{id})">"#);
    }

    /// Closes the innermost group.
    pub fn end_group(&mut self) {
        self.body.push_str("</g>\n");
    }

    /// The document's text.
    #[must_use]
    pub fn finish(self) -> String {
        format!(
            concat!(
                r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}">"#,
                "\n<defs>\n{defs}</defs>\n{body}</svg>\n"
            ),
            w = self.width,
            h = self.height,
            defs = self.defs,
            body = self.body,
        )
    }
}

fn point_list(points: &[(f64, f64)]) -> String {
    let mut s = String::with_capacity(points.len() * 16);
    for (x, y) in points {
        let _ = write!(s, "{x:.2},{y:.2} ");
    }
    s.pop();
    s
}

/// Escapes XML's special characters.
#[must_use]
pub fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            c => s.push(c),
        }
    }
    s
}

/// A rectangle of data coordinates drawn into a rectangle of pixels.
/// `x` grows to the right; `y` grows downwards when `y_down` (the top view
/// of a road, as highway-env draws it) and upwards otherwise (a chart).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Left edge, px.
    pub left: f64,
    /// Top edge, px.
    pub top: f64,
    /// Width, px.
    pub width: f64,
    /// Height, px.
    pub height: f64,
    /// Data range shown along `x`.
    pub x: (f64, f64),
    /// Data range shown along `y`.
    pub y: (f64, f64),
    /// Whether `y` grows downwards.
    pub y_down: bool,
    /// Whether `x` ticks fall on whole numbers only (steps, counts).
    pub integer_x: bool,
}

impl Frame {
    /// Pixels per data unit along `x`.
    #[must_use]
    pub fn sx(&self) -> f64 {
        self.width / span(self.x)
    }

    /// Pixels per data unit along `y`.
    #[must_use]
    pub fn sy(&self) -> f64 {
        self.height / span(self.y)
    }

    /// The pixel of a data point.
    #[must_use]
    pub fn px(&self, x: f64, y: f64) -> (f64, f64) {
        let u = self.left + (x - self.x.0) * self.sx();
        let v = if self.y_down {
            self.top + (y - self.y.0) * self.sy()
        } else {
            self.top + self.height - (y - self.y.0) * self.sy()
        };
        (u, v)
    }

    fn x_ticks(&self) -> Vec<f64> {
        let mut ticks = nice_ticks(self.x.0, self.x.1, (self.width / 90.0).clamp(2.0, 12.0));
        if self.integer_x {
            ticks.retain(|t| (t - t.round()).abs() < 1e-9);
        }
        ticks
    }

    fn y_ticks(&self) -> Vec<f64> {
        nice_ticks(self.y.0, self.y.1, (self.height / 40.0).clamp(2.0, 8.0))
    }

    /// Opens a group clipped to the frame (close with [`Svg::end_group`]).
    pub fn clip(&self, svg: &mut Svg) {
        svg.begin_clip(self.left, self.top, self.width, self.height);
    }

    /// The frame's border, ticks with labels, and axis titles.
    pub fn axes(&self, svg: &mut Svg, x_title: &str, y_title: &str) {
        self.y_axis(svg, y_title);
        let (l, t, w, h) = (self.left, self.top, self.width, self.height);
        let label = r##"fill="#333333""##;
        for x in self.x_ticks() {
            let (u, _) = self.px(x, self.y.0);
            svg.line(
                (u, t + h),
                (u, t + h + 5.0),
                r##"stroke="#444444" stroke-width="1""##,
            );
            svg.text((u, t + h + 17.0), 11.0, "middle", &tick_label(x), label);
        }
        svg.text((l + w / 2.0, t + h + 33.0), 12.0, "middle", x_title, label);
    }

    /// The frame's border, the `y` ticks with labels and the `y` title (for
    /// a chart whose `x` is categories labelled by the caller).
    pub fn y_axis(&self, svg: &mut Svg, y_title: &str) {
        let (l, t, w, h) = (self.left, self.top, self.width, self.height);
        svg.rect(
            l,
            t,
            w,
            h,
            r##"fill="none" stroke="#444444" stroke-width="1""##,
        );
        let label = r##"fill="#333333""##;
        for y in self.y_ticks() {
            let (_, v) = self.px(self.x.0, y);
            svg.line(
                (l - 5.0, v),
                (l, v),
                r##"stroke="#444444" stroke-width="1""##,
            );
            svg.text((l - 8.0, v + 4.0), 11.0, "end", &tick_label(y), label);
        }
        let (cx, cy) = (l - 44.0, t + h / 2.0);
        svg.text(
            (cx, cy),
            12.0,
            "middle",
            y_title,
            &format!(r##"fill="#333333" transform="rotate(-90 {cx:.2} {cy:.2})""##),
        );
    }

    /// Only the `x` ticks and their labels, under the frame (for small
    /// multiples that share one axis title).
    pub fn x_ticks_only(&self, svg: &mut Svg) {
        let bottom = self.top + self.height;
        for x in self.x_ticks() {
            let (u, _) = self.px(x, self.y.0);
            svg.line(
                (u, bottom),
                (u, bottom + 4.0),
                r##"stroke="#666666" stroke-width="1""##,
            );
            svg.text(
                (u, bottom + 14.0),
                10.0,
                "middle",
                &tick_label(x),
                r##"fill="#555555""##,
            );
        }
    }

    /// Light grid lines at the ticks.
    pub fn grid(&self, svg: &mut Svg) {
        let attrs = r##"stroke="#e4e4e4" stroke-width="1""##;
        for x in self.x_ticks() {
            let (u, _) = self.px(x, self.y.0);
            svg.line((u, self.top), (u, self.top + self.height), attrs);
        }
        for y in self.y_ticks() {
            let (_, v) = self.px(self.x.0, y);
            svg.line((self.left, v), (self.left + self.width, v), attrs);
        }
    }
}

fn span(range: (f64, f64)) -> f64 {
    let d = range.1 - range.0;
    if d.abs() < 1e-9 { 1.0 } else { d }
}

/// Round tick positions (1, 2 or 5 times a power of ten apart), about
/// `target` of them, inside `[lo, hi]`.
#[must_use]
pub fn nice_ticks(lo: f64, hi: f64, target: f64) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return Vec::new();
    }
    let raw = (hi - lo) / target.max(1.0);
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let mut ticks = Vec::new();
    let mut k = (lo / step).ceil();
    while k * step <= hi + step * 1e-9 && ticks.len() < 100 {
        ticks.push(k * step);
        k += 1.0;
    }
    ticks
}

fn tick_label(v: f64) -> String {
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    if (v - v.round()).abs() < 1e-9 {
        format!("{v:.0}")
    } else if (v * 10.0 - (v * 10.0).round()).abs() < 1e-9 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// What a legend entry shows beside its label.
#[derive(Clone, Debug)]
pub enum Swatch {
    /// A short line drawn with these attributes.
    Line(String),
    /// A small rectangle drawn with these attributes.
    Box(String),
}

/// Legend entries in a row (or several rows when `width` is exceeded),
/// starting at `(x, y)`; returns the height used.
pub fn legend(svg: &mut Svg, x: f64, y: f64, width: f64, entries: &[(Swatch, String)]) -> f64 {
    let (mut u, mut v) = (x, y);
    for (swatch, label) in entries {
        let w = 34.0 + 6.6 * label.chars().count() as f64;
        if u + w > x + width && u > x {
            u = x;
            v += 18.0;
        }
        match swatch {
            Swatch::Line(attrs) => svg.line((u, v - 4.0), (u + 22.0, v - 4.0), attrs),
            Swatch::Box(attrs) => svg.rect(u + 3.0, v - 10.0, 16.0, 10.0, attrs),
        }
        svg.text((u + 28.0, v), 11.0, "start", label, r##"fill="#222222""##);
        u += w + 10.0;
    }
    v - y + 18.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_inside() {
        let t = nice_ticks(0.0, 1.0, 5.0);
        let want = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        assert_eq!(t.len(), want.len());
        assert!(
            t.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
            "{t:?}"
        );
        let t = nice_ticks(137.0, 612.0, 6.0);
        assert_eq!(t.first().copied(), Some(200.0));
        assert_eq!(t.last().copied(), Some(600.0));
        assert!(nice_ticks(1.0, 1.0, 5.0).is_empty());
        assert!(nice_ticks(f64::NAN, 1.0, 5.0).is_empty());
    }

    #[test]
    fn frames_map_corners() {
        let f = Frame {
            left: 10.0,
            top: 20.0,
            width: 100.0,
            height: 50.0,
            x: (0.0, 10.0),
            y: (0.0, 5.0),
            y_down: false,
            integer_x: false,
        };
        assert_eq!(f.px(0.0, 0.0), (10.0, 70.0));
        assert_eq!(f.px(10.0, 5.0), (110.0, 20.0));
        let down = Frame { y_down: true, ..f };
        assert_eq!(down.px(0.0, 0.0), (10.0, 20.0));
    }

    #[test]
    fn text_is_escaped_and_the_document_closes() {
        let mut svg = Svg::new(10.0, 10.0);
        svg.text((0.0, 0.0), 10.0, "start", "a<b & c", "");
        let doc = svg.finish();
        assert!(doc.starts_with("<svg"));
        assert!(doc.contains("a&lt;b &amp; c"));
        assert!(doc.trim_end().ends_with("</svg>"));
    }
}
