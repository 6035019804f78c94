//! Server-side SVG of an Allan-deviation curve: log-log axes, the confidence band, the
//! measured points, the Hadamard deviation, and the fitted IEEE 952 slope lines (drawn for
//! the significant terms, value > 2u; the others are listed as "n.s.").
//!
//! Plain SVG 1.1, no script; every label is a number or a fixed string, names are escaped.

use std::fmt::Write as _;

use html_escape::encode_text as text;

use crate::storage::NoiseChannelView;

const WIDTH: f64 = 720.0;
const HEIGHT: f64 = 460.0;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 170.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 56.0;

/// The slope lines: (symbol, exponent k of σ² = C·τ^k, colour, IEEE 952 slope label).
const SLOPES: [(&str, i32, &str, &str); 5] = [
    ("Q", -2, "#8e44ad", "−1"),
    ("N", -1, "#2471a3", "−½"),
    ("B", 0, "#1e8449", "0"),
    ("K", 1, "#ca6f1e", "+½"),
    ("R", 2, "#c0392b", "+1"),
];

/// Decade-aligned log10 range covering `values` (positive and finite only).
fn decades(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .map(f64::log10)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return None;
    }
    let (lo, hi) = (lo.floor(), hi.ceil());
    Some((lo, if hi > lo { hi } else { lo + 1.0 }))
}

/// The SVG document for one channel's curves.
pub fn allan_svg(serial: &str, run_id: i64, view: &NoiseChannelView) -> String {
    let pts = &view.allan;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" \
         viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"sans-serif\" font-size=\"12\">"
    );
    let _ = writeln!(
        out,
        "<title>Allan deviation, {} run {run_id} channel {}</title>",
        text(serial),
        text(&view.channel)
    );
    let _ = writeln!(
        out,
        "<rect width=\"{WIDTH}\" height=\"{HEIGHT}\" fill=\"white\"/>\n\
         <text x=\"{LEFT}\" y=\"24\" font-size=\"14\">{} · run {run_id} · channel {} · {} input, {} samples at {} Hz</text>",
        text(serial),
        text(&view.channel),
        text(&view.input),
        view.samples,
        view.rate_hz
    );
    let (Some((x0, x1)), Some((y0, y1))) = (
        decades(pts.iter().map(|p| p.tau_s)),
        decades(pts.iter().flat_map(|p| [p.dev, p.ci_low, p.ci_high])),
    ) else {
        out.push_str("<text x=\"100\" y=\"200\">no points</text>\n</svg>\n");
        return out;
    };
    let plot_w = WIDTH - LEFT - RIGHT;
    let plot_h = HEIGHT - TOP - BOTTOM;
    let x = |tau: f64| LEFT + (tau.log10() - x0) / (x1 - x0) * plot_w;
    let y = |dev: f64| TOP + (y1 - dev.log10()) / (y1 - y0) * plot_h;
    let _ = writeln!(
        out,
        "<defs><clipPath id=\"plot\"><rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{plot_w}\" height=\"{plot_h}\"/></clipPath></defs>\n\
         <rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{plot_w}\" height=\"{plot_h}\" fill=\"none\" stroke=\"#444\"/>"
    );
    // Decade grid and labels.
    for k in (x0 as i32)..=(x1 as i32) {
        let gx = x(10f64.powi(k));
        let _ = writeln!(
            out,
            "<line x1=\"{gx:.1}\" y1=\"{TOP}\" x2=\"{gx:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>\
             <text x=\"{gx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">1e{k}</text>",
            TOP + plot_h,
            TOP + plot_h + 16.0
        );
    }
    for k in (y0 as i32)..=(y1 as i32) {
        let gy = y(10f64.powi(k));
        let _ = writeln!(
            out,
            "<line x1=\"{LEFT}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#ddd\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">1e{k}</text>",
            LEFT + plot_w,
            LEFT - 6.0,
            gy + 4.0
        );
    }
    let _ = writeln!(
        out,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">averaging time τ [s]</text>\
         <text transform=\"translate(18 {:.1}) rotate(-90)\" text-anchor=\"middle\">deviation σ(τ) [V]</text>",
        LEFT + plot_w / 2.0,
        HEIGHT - 12.0,
        TOP + plot_h / 2.0
    );
    out.push_str("<g clip-path=\"url(#plot)\">\n");
    // Confidence band: upper ends forward, lower ends back.
    let band: Vec<String> = pts
        .iter()
        .filter(|p| p.ci_low > 0.0 && p.ci_high.is_finite())
        .map(|p| format!("{:.1},{:.1}", x(p.tau_s), y(p.ci_high)))
        .chain(
            pts.iter()
                .rev()
                .filter(|p| p.ci_low > 0.0 && p.ci_high.is_finite())
                .map(|p| format!("{:.1},{:.1}", x(p.tau_s), y(p.ci_low))),
        )
        .collect();
    if !band.is_empty() {
        let _ = writeln!(
            out,
            "<polygon class=\"ci-band\" points=\"{}\" fill=\"#2471a3\" fill-opacity=\"0.18\" stroke=\"none\"/>",
            band.join(" ")
        );
    }
    // Fitted slope lines over the whole τ range.
    if let Some(c) = view.model_coefficients {
        for (i, (symbol, k, colour, _)) in SLOPES.iter().enumerate() {
            if c[i] > 0.0
                && view
                    .terms
                    .iter()
                    .any(|t| t.term == *symbol && t.significant)
            {
                let s = |tau: f64| (c[i] * tau.powi(*k)).sqrt();
                let (ta, tb) = (10f64.powf(x0), 10f64.powf(x1));
                let _ = writeln!(
                    out,
                    "<line class=\"slope slope-{symbol}\" x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" \
                     stroke=\"{colour}\" stroke-dasharray=\"6 4\"/>",
                    x(ta),
                    y(s(ta)),
                    x(tb),
                    y(s(tb))
                );
            }
        }
    }
    let line = |points: &[strapcal_procedures::allan::AllanPoint]| -> String {
        points
            .iter()
            .filter(|p| p.dev > 0.0)
            .map(|p| format!("{:.1},{:.1}", x(p.tau_s), y(p.dev)))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let _ = writeln!(
        out,
        "<polyline class=\"hdev\" points=\"{}\" fill=\"none\" stroke=\"#777\" stroke-dasharray=\"2 3\"/>\n\
         <polyline class=\"adev\" points=\"{}\" fill=\"none\" stroke=\"#154360\" stroke-width=\"2\"/>",
        line(&view.hadamard),
        line(pts)
    );
    for p in pts.iter().filter(|p| p.dev > 0.0) {
        let _ = writeln!(
            out,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"#154360\"><title>τ = {:e} s: σ = {:.4e} V [{:.4e}, {:.4e}], {} terms</title></circle>",
            x(p.tau_s),
            y(p.dev),
            p.tau_s,
            p.dev,
            p.ci_low,
            p.ci_high,
            p.n_terms
        );
    }
    out.push_str("</g>\n");
    // Legend with the terms.
    let lx = LEFT + plot_w + 12.0;
    let mut ly = TOP + 10.0;
    let legend = |out: &mut String, ly: &mut f64, colour: &str, dash: &str, label: String| {
        let _ = writeln!(
            out,
            "<line x1=\"{lx}\" y1=\"{y0}\" x2=\"{:.1}\" y2=\"{y0}\" stroke=\"{colour}\" stroke-width=\"2\" stroke-dasharray=\"{dash}\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            lx + 22.0,
            lx + 28.0,
            *ly + 4.0,
            text(&label),
            y0 = *ly
        );
        *ly += 18.0;
    };
    legend(
        &mut out,
        &mut ly,
        "#154360",
        "none",
        "ADEV (overlapping)".into(),
    );
    legend(
        &mut out,
        &mut ly,
        "#2471a3",
        "none",
        "confidence band".into(),
    );
    legend(&mut out, &mut ly, "#777", "2 3", "HDEV (Hadamard)".into());
    for (symbol, _, colour, slope) in SLOPES {
        if let Some(t) = view.terms.iter().find(|t| t.term == symbol) {
            legend(
                &mut out,
                &mut ly,
                colour,
                "6 4",
                format!("{symbol} (slope {slope})"),
            );
            let _ = writeln!(
                out,
                "<text class=\"term\" x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{:.3e} ± {:.1e} {}</text>",
                lx + 4.0,
                ly,
                t.value,
                t.u,
                text(&t.unit)
            );
            ly += 18.0;
        }
    }
    out.push_str("</svg>\n");
    out
}
