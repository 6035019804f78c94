//! Server-side SVG of values with ±u error bars on a linear axis: the coefficient drift plots
//! (one point per calibration, oldest left) and the verification residuals of a sensor set
//! (one point per segment and axis, with the ±2u band of a residual consistent with zero).
//!
//! Plain SVG 1.1, no script; every text is escaped. Each point is a `<g class="point">`
//! holding its bar (`<line class="u-bar">`, value ± u) and its marker, with a `<title>`
//! tooltip.

use std::fmt::Write as _;

use html_escape::encode_text as text;

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 300.0;
const LEFT: f64 = 88.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 36.0;
const BOTTOM: f64 = 64.0;

/// One point: a value with its standard uncertainty, in the chart's unit.
#[derive(Debug, Clone)]
pub(super) struct Point {
    /// Below the axis (e.g. `#12`, `3 x`).
    pub label: String,
    /// The tooltip.
    pub title: String,
    /// The value.
    pub value: f64,
    /// Its standard uncertainty (the bar is value ± u).
    pub u: f64,
}

/// A chart of points with error bars.
#[derive(Debug, Clone)]
pub(super) struct Chart {
    /// Above the plot.
    pub title: String,
    /// Along the y axis, with the unit.
    pub y_label: String,
    /// Along the x axis.
    pub x_label: String,
    /// The points, left to right.
    pub points: Vec<Point>,
    /// Draw each point's ±2u as a light band around zero (residuals: a point outside its
    /// band is more than 2u from zero) and the zero line.
    pub zero_band: bool,
}

/// The SVG document of `chart`.
pub(super) fn chart_svg(chart: &Chart) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" \
         viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"sans-serif\" font-size=\"11\" \
         role=\"img\" aria-label=\"{}\">\n<title>{}</title>\n\
         <rect width=\"{WIDTH}\" height=\"{HEIGHT}\" fill=\"white\"/>\n\
         <text x=\"{LEFT}\" y=\"20\" font-size=\"13\">{}</text>",
        text(&chart.title),
        text(&chart.title),
        text(&chart.title)
    );
    let finite: Vec<&Point> = chart
        .points
        .iter()
        .filter(|p| p.value.is_finite() && p.u.is_finite())
        .collect();
    if finite.is_empty() {
        out.push_str("<text x=\"100\" y=\"150\">no points</text>\n</svg>\n");
        return out;
    }
    let reach = if chart.zero_band { 2.0 } else { 1.0 };
    let (mut lo, mut hi) = finite
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            let u = p.u.abs() * reach;
            (a.min(p.value - u), b.max(p.value + u))
        });
    if chart.zero_band {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    if hi - lo <= 0.0 {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 1e-3 };
        lo -= pad;
        hi += pad;
    }
    let pad = (hi - lo) * 0.08;
    let (lo, hi) = (lo - pad, hi + pad);
    let plot_w = WIDTH - LEFT - RIGHT;
    let plot_h = HEIGHT - TOP - BOTTOM;
    let n = chart.points.len();
    let step = plot_w / n as f64;
    let x = |i: usize| LEFT + step * (i as f64 + 0.5);
    let y = |v: f64| TOP + (hi - v) / (hi - lo) * plot_h;
    let _ = writeln!(
        out,
        "<rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{plot_w}\" height=\"{plot_h}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for k in 0..=4 {
        let v = lo + (hi - lo) * f64::from(k) / 4.0;
        let gy = y(v);
        let _ = writeln!(
            out,
            "<line x1=\"{LEFT}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#e3e3e3\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            LEFT + plot_w,
            LEFT - 6.0,
            gy + 4.0,
            tick(v, hi - lo)
        );
    }
    if chart.zero_band {
        let _ = writeln!(
            out,
            "<line class=\"zero\" x1=\"{LEFT}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#888\"/>",
            y(0.0),
            LEFT + plot_w,
            y(0.0)
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\
         <text transform=\"translate(16 {:.1}) rotate(-90)\" text-anchor=\"middle\">{}</text>",
        LEFT + plot_w / 2.0,
        HEIGHT - 8.0,
        text(&chart.x_label),
        TOP + plot_h / 2.0,
        text(&chart.y_label)
    );
    // Label every point while they fit, else about twelve of them.
    let label_every = n.div_ceil(12).max(1);
    for (i, p) in chart.points.iter().enumerate() {
        let px = x(i);
        if i % label_every == 0 {
            let _ = writeln!(
                out,
                "<text x=\"{px:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
                TOP + plot_h + 16.0,
                text(&p.label)
            );
        }
        if !(p.value.is_finite() && p.u.is_finite()) {
            continue;
        }
        let u = p.u.abs();
        if chart.zero_band {
            let _ = writeln!(
                out,
                "<rect class=\"band\" x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#2471a3\" fill-opacity=\"0.12\"/>",
                px - step * 0.3,
                y(2.0 * u),
                step * 0.6,
                (y(-2.0 * u) - y(2.0 * u)).max(0.5)
            );
        }
        let outside = chart.zero_band && p.value.abs() > 2.0 * u;
        let colour = if outside { "#c0392b" } else { "#154360" };
        let _ = writeln!(
            out,
            "<g class=\"point\"><title>{}</title>\
             <line class=\"u-bar\" x1=\"{px:.1}\" y1=\"{:.1}\" x2=\"{px:.1}\" y2=\"{:.1}\" stroke=\"{colour}\"/>\
             <line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\"/>\
             <line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\"/>\
             <circle cx=\"{px:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/></g>",
            text(&p.title),
            y(p.value + u),
            y(p.value - u),
            px - 4.0,
            y(p.value + u),
            px + 4.0,
            y(p.value + u),
            px - 4.0,
            y(p.value - u),
            px + 4.0,
            y(p.value - u),
            y(p.value)
        );
    }
    out.push_str("</svg>\n");
    out
}

/// A tick label with as many decimals as the span needs.
fn tick(v: f64, span: f64) -> String {
    let decimals = (2.0 - span.log10().floor()).clamp(0.0, 12.0) as usize;
    if !(1e-6..=1e7).contains(&span) {
        format!("{v:.3e}")
    } else {
        format!("{v:.decimals$}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_group_per_point_with_its_bar() {
        let chart = Chart {
            title: "b_x <drift>".into(),
            y_label: "mg".into(),
            x_label: "run".into(),
            points: (0..3)
                .map(|i| Point {
                    label: format!("#{i}"),
                    title: format!("run {i}"),
                    value: f64::from(i),
                    u: 0.1,
                })
                .collect(),
            zero_band: false,
        };
        let svg = chart_svg(&chart);
        assert_eq!(svg.matches("class=\"point\"").count(), 3, "{svg}");
        assert_eq!(svg.matches("class=\"u-bar\"").count(), 3, "{svg}");
        assert!(svg.contains("&lt;drift&gt;"), "{svg}");
    }
}
