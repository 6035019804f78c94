//! Server-side SVG of one parameter of a thermal model against temperature (device page,
//! `GET /devices/{serial}/thermal/{group}/{index}.svg`): the points the model was fitted to
//! and the held-out ones with their ±u bars (value, and temperature where the bar is wider
//! than the marker), coloured by leg (soak, heating, cooling; held-out points hollow), the
//! fitted mid curve (hysteresis term 0) over the model's calibrated range with its ±u(T)
//! band from [`ThermalModel::evaluate`] (so it includes the shared covariance and the shared
//! temperature u), and, for a parameter with a hysteresis term h, the heating and cooling
//! curves mid ± h(T)/2 as thin lines and h ± u (at T₀) printed under the title.
//!
//! Values are shown in the device page's datasheet units ([`super::coefficient_list`]);
//! when the values' spread is tiny against their size the axis shows them relative to the
//! value at T₀ and says so. Non-finite numbers are skipped, with a note in the drawing.
//!
//! Plain SVG 1.1, no script; every text is escaped.

use std::fmt::Write as _;

use html_escape::encode_text as text;
use strapcal_procedures::thermal::{Leg, ThermalModel, ThermalPoint};

use super::coefficient_list::{display, format_number};

/// The drawing's size, px (the device page lays them out at this size).
pub(super) const WIDTH: f64 = 400.0;
/// See [`WIDTH`].
pub(super) const HEIGHT: f64 = 290.0;
const LEFT: f64 = 72.0;
const RIGHT: f64 = 14.0;
const TOP: f64 = 42.0;
const BOTTOM: f64 = 62.0;

/// Temperatures the curve and band are evaluated at across the calibrated range.
const CURVE_SAMPLES: usize = 48;
/// Shown relative to the value at T₀ when |value| exceeds the spread this many times.
const RELATIVE_ABOVE: f64 = 1e3;

const SOAK: &str = "#1e8449";
const HEATING: &str = "#c0392b";
const COOLING: &str = "#2471a3";
const CURVE: &str = "#222222";
const BAND: &str = "#7f8c8d";

/// How a parameter is shown: `(stored − reference) × scale` in `unit`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Shown {
    /// What the shown value is (`bias`, `gain − 1`, or the parameter's name).
    pub quantity: String,
    /// Subtracted from the stored value before scaling.
    pub reference: f64,
    /// Stored unit → shown unit.
    pub scale: f64,
    /// The shown unit.
    pub unit: String,
}

impl Shown {
    fn value(&self, v: f64) -> f64 {
        (v - self.reference) * self.scale
    }
}

/// How parameter `name` (stored `unit`) of thermal group `group` (`accelerometer`, `gyro`,
/// `channels`) is shown: the device page's unit for it, else its stored unit as is.
pub(super) fn shown(group: &str, name: &str, unit: &str) -> Shown {
    let known = match group {
        "channels" => match name.rsplit_once('.') {
            Some((channel, "offset_v")) => display("offset", channel),
            Some((channel, "gain")) => display("gain", channel),
            _ => None,
        },
        "accelerometer" | "gyro" => display(group, name),
        _ => None,
    };
    match known {
        Some(d) => Shown {
            quantity: d.quantity.to_owned(),
            reference: d.reference,
            scale: d.scale,
            unit: d.unit.to_owned(),
        },
        None => Shown {
            quantity: name.to_owned(),
            reference: 0.0,
            scale: 1.0,
            unit: unit.to_owned(),
        },
    }
}

fn leg_colour(leg: Leg) -> (&'static str, &'static str) {
    match leg {
        Leg::Soak => ("soak", SOAK),
        Leg::Heating => ("heating", HEATING),
        Leg::Cooling => ("cooling", COOLING),
    }
}

/// A "nice" tick step (1, 2 or 5 × 10ⁿ) giving about five ticks over `span`.
fn nice_step(span: f64) -> f64 {
    let raw = span / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let f = raw / magnitude;
    let nice = if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

/// The ticks of [lo, hi] with their labels: fixed decimals for steps of 1e-3 up and values
/// below 1e6, else exponent form.
fn ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let step = nice_step(hi - lo);
    if !(step.is_finite() && step > 0.0) {
        return Vec::new();
    }
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let max_abs = lo.abs().max(hi.abs());
    let fixed = step >= 1e-3 && max_abs < 1e6;
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let digits = ((max_abs / step).log10().ceil()).clamp(1.0, 5.0) as usize;
    (first..=last)
        .take(40)
        .map(|i| {
            let v = i as f64 * step;
            let label = if i == 0 {
                "0".to_owned()
            } else if fixed {
                format!("{v:.decimals$}")
            } else {
                format!("{v:.digits$e}", digits = digits - 1)
            };
            (v, label)
        })
        .collect()
}

/// `v ± u` with u to two significant digits and v to the same decimal place; exponent
/// form, `(v ± u)eN`, where fixed decimals would need more than eight places.
fn plus_minus(v: f64, u: f64) -> String {
    if !(u > 0.0 && u.is_finite() && v.is_finite()) {
        return format!("{} ± {}", format_number(v, 4), format_number(u, 2));
    }
    let decimals = 1 - u.log10().floor() as i32;
    if decimals <= 0 {
        return format!("{v:.0} ± {u:.0}");
    }
    if decimals <= 8 && v.abs() < 1e6 {
        let d = decimals as usize;
        return format!("{v:.d$} ± {u:.d$}");
    }
    let e = v.abs().max(u).log10().floor() as i32;
    let k = (e + decimals).clamp(0, 8) as usize;
    let scale = 10f64.powi(-e);
    format!("({:.k$} ± {:.k$})e{e}", v * scale, u * scale)
}

/// [lo, hi] widened by `pad` of its span, and to a usable span if it is a single value.
fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    let (lo, hi) = if hi - lo > 0.0 {
        (lo, hi)
    } else {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 1e-3 };
        (lo - d, hi + d)
    };
    let p = (hi - lo) * pad;
    (lo - p, hi + p)
}

/// One point as drawn, shown units before the relative reference.
struct Drawn<'a> {
    point: &'a ThermalPoint,
    value: f64,
    u: f64,
}

/// One curve sample: temperature, shown mid value, its u.
type Sample = (f64, f64, f64);

/// The SVG document of parameter `k` of `model` with `points` (the group's, in stored
/// order); `context` (e.g. the serial and run) goes into the document's `<title>`.
pub(super) fn thermal_svg(
    context: &str,
    model: &ThermalModel,
    points: &[ThermalPoint],
    k: usize,
    shown: &Shown,
) -> String {
    let mut out = String::new();
    let Some(par) = model.parameters.get(k) else {
        let _ = writeln!(
            out,
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" \
             viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"sans-serif\" font-size=\"11\">\n\
             <text class=\"note\" x=\"20\" y=\"40\">no parameter #{k} in this model</text>\n</svg>"
        );
        return out;
    };
    let heading = format!("{} · {} [{}]", par.name, shown.quantity, shown.unit);
    let _ = writeln!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" \
         viewBox=\"0 0 {WIDTH} {HEIGHT}\" font-family=\"sans-serif\" font-size=\"10\" \
         role=\"img\" aria-label=\"{}\">\n<title>{} — {}</title>\n\
         <rect width=\"{WIDTH}\" height=\"{HEIGHT}\" fill=\"white\"/>\n\
         <text class=\"heading\" x=\"8\" y=\"16\" font-size=\"13\">{}</text>",
        text(&heading),
        text(context),
        text(&heading),
        text(&heading)
    );
    let mut notes: Vec<String> = Vec::new();

    // The points, shown units; the non-finite ones are left out and counted.
    let mut drawn = Vec::with_capacity(points.len());
    let mut skipped = 0;
    for p in points {
        let value = p.values.get(k).map(|v| shown.value(*v));
        let u = p
            .covariance
            .get(k)
            .and_then(|r| r.get(k))
            .map(|v| v.max(0.0).sqrt() * shown.scale.abs());
        match (value, u) {
            (Some(value), Some(u))
                if value.is_finite()
                    && u.is_finite()
                    && p.temperature_c.is_finite()
                    && p.u_temperature_c.is_finite() =>
            {
                drawn.push(Drawn { point: p, value, u })
            }
            _ => skipped += 1,
        }
    }
    if skipped > 0 {
        notes.push(format!("{skipped} point(s) not drawn: not finite"));
    }

    // The mid curve and its band from the model's own evaluation.
    let [r0, r1] = model.range_c;
    let mut curve: Vec<Sample> = Vec::with_capacity(CURVE_SAMPLES);
    let mut curve_error = None;
    if r0.is_finite() && r1.is_finite() && r1 >= r0 {
        for i in 0..CURVE_SAMPLES {
            let t = r0 + (r1 - r0) * i as f64 / (CURVE_SAMPLES - 1) as f64;
            match model.evaluate(t) {
                Ok(e) => {
                    let (v, u) = (shown.value(e.values[k]), e.u[k] * shown.scale.abs());
                    if v.is_finite() && u.is_finite() {
                        curve.push((t, v, u));
                    }
                }
                Err(e) => curve_error = Some(e.to_string()),
            }
        }
    }
    if curve.len() < 2 {
        notes.push(match curve_error {
            Some(e) => format!("fitted curve not drawn: {e}"),
            None => "fitted curve not drawn: not finite".to_owned(),
        });
        curve.clear();
    }
    let hysteresis = par
        .hysteresis
        .as_ref()
        .filter(|h| h.value.is_finite() && h.u.is_finite());
    let h = hysteresis.map(|h| (h.value * shown.scale, h.u * shown.scale.abs()));
    // The hysteresis h(T) along the curve (it changes with T for orders above 1).
    let h_along: Vec<f64> = curve
        .iter()
        .map(|(t, _, _)| hysteresis.map_or(0.0, |h| h.at(*t, model.t0_c) * shown.scale))
        .collect();

    // Data ranges.
    let half_h = h_along.iter().fold(0.0f64, |m, h| m.max(h.abs() / 2.0));
    let ys = drawn
        .iter()
        .flat_map(|d| [d.value - d.u, d.value + d.u])
        .chain(
            curve
                .iter()
                .flat_map(|(_, v, u)| [v - u.max(half_h), v + u.max(half_h)]),
        );
    let (ylo, yhi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if !(ylo.is_finite() && yhi.is_finite()) {
        notes.push("nothing to draw".to_owned());
        write_notes(&mut out, &notes);
        out.push_str("</svg>\n");
        return out;
    }
    let xs = drawn
        .iter()
        .flat_map(|d| {
            let t = d.point.temperature_c;
            [t - d.point.u_temperature_c, t + d.point.u_temperature_c]
        })
        .chain(curve.iter().map(|(t, _, _)| *t));
    let (xlo, xhi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });

    // Relative to the value at T₀ when the absolute values would drown the spread.
    let at_t0 = shown.value(par.coefficients.first().copied().unwrap_or(f64::NAN));
    let relative = at_t0.is_finite()
        && ylo.abs().max(yhi.abs()) > RELATIVE_ABOVE * (yhi - ylo).max(f64::MIN_POSITIVE);
    let offset = if relative { at_t0 } else { 0.0 };
    let (ylo, yhi) = padded(ylo - offset, yhi - offset, 0.08);
    let (xlo, xhi) = padded(xlo, xhi, 0.04);

    let mut subtitle = Vec::new();
    if let Some((hv, hu)) = h {
        let changing = hysteresis.is_some_and(|h| !h.higher.is_empty());
        subtitle.push(format!(
            "h{} = {} {} (heating − cooling{})",
            if changing { "(T₀)" } else { "" },
            plus_minus(hv, hu),
            shown.unit,
            if changing { ", changing with T" } else { "" }
        ));
    }
    if relative {
        subtitle.push(format!(
            "relative to {} {} at T₀ = {} °C",
            format_number(at_t0, 7),
            shown.unit,
            model.t0_c
        ));
    }
    if !subtitle.is_empty() {
        let _ = writeln!(
            out,
            "<text class=\"subtitle\" x=\"8\" y=\"31\">{}</text>",
            text(&subtitle.join(" · "))
        );
    }

    let plot_w = WIDTH - LEFT - RIGHT;
    let plot_h = HEIGHT - TOP - BOTTOM;
    let x = |t: f64| LEFT + (t - xlo) / (xhi - xlo) * plot_w;
    let y = |v: f64| TOP + (yhi - (v - offset)) / (yhi - ylo) * plot_h;
    let _ = writeln!(
        out,
        "<defs><clipPath id=\"plot\"><rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{plot_w}\" height=\"{plot_h}\"/></clipPath></defs>\n\
         <rect x=\"{LEFT}\" y=\"{TOP}\" width=\"{plot_w}\" height=\"{plot_h}\" fill=\"none\" stroke=\"#444\"/>"
    );
    for (v, label) in ticks(ylo, yhi) {
        let gy = TOP + (yhi - v) / (yhi - ylo) * plot_h;
        let _ = writeln!(
            out,
            "<line x1=\"{LEFT}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#e3e3e3\"/>\
             <text class=\"y-tick\" x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            LEFT + plot_w,
            LEFT - 5.0,
            gy + 3.5,
            text(&label)
        );
    }
    for (t, label) in ticks(xlo, xhi) {
        let gx = x(t);
        let _ = writeln!(
            out,
            "<line x1=\"{gx:.1}\" y1=\"{TOP}\" x2=\"{gx:.1}\" y2=\"{:.1}\" stroke=\"#e3e3e3\"/>\
             <text class=\"x-tick\" x=\"{gx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            TOP + plot_h,
            TOP + plot_h + 13.0,
            text(&label)
        );
    }
    let y_label = if relative {
        format!("Δ {} from T₀ [{}]", shown.quantity, shown.unit)
    } else {
        format!("{} [{}]", shown.quantity, shown.unit)
    };
    let _ = writeln!(
        out,
        "<text class=\"x-label\" x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">temperature [°C]</text>\
         <text class=\"y-label\" transform=\"translate(12 {:.1}) rotate(-90)\" text-anchor=\"middle\">{}</text>",
        LEFT + plot_w / 2.0,
        TOP + plot_h + 27.0,
        TOP + plot_h / 2.0,
        text(&y_label)
    );

    out.push_str("<g clip-path=\"url(#plot)\">\n");
    if (xlo..=xhi).contains(&model.t0_c) {
        let gx = x(model.t0_c);
        let _ = writeln!(
            out,
            "<line class=\"t0\" x1=\"{gx:.1}\" y1=\"{TOP}\" x2=\"{gx:.1}\" y2=\"{:.1}\" stroke=\"#999\" stroke-dasharray=\"2 3\"><title>T₀ = {} °C</title></line>",
            TOP + plot_h,
            model.t0_c
        );
    }
    if !curve.is_empty() {
        let band: Vec<String> = curve
            .iter()
            .map(|(t, v, u)| format!("{:.1},{:.1}", x(*t), y(v + u)))
            .chain(
                curve
                    .iter()
                    .rev()
                    .map(|(t, v, u)| format!("{:.1},{:.1}", x(*t), y(v - u))),
            )
            .collect();
        let _ = writeln!(
            out,
            "<polygon class=\"band\" points=\"{}\" fill=\"{BAND}\" fill-opacity=\"0.28\" stroke=\"none\"/>",
            band.join(" ")
        );
        // The mid curve (side 0) or a leg's: mid ± h(T)/2.
        let line = |side: f64| {
            curve
                .iter()
                .zip(&h_along)
                .map(|((t, v, _), h)| format!("{:.1},{:.1}", x(*t), y(v + side * h / 2.0)))
                .collect::<Vec<_>>()
                .join(" ")
        };
        if h.is_some() {
            let _ = writeln!(
                out,
                "<polyline class=\"fit-heating\" points=\"{}\" fill=\"none\" stroke=\"{HEATING}\" stroke-width=\"0.8\" stroke-dasharray=\"4 2\"/>\n\
                 <polyline class=\"fit-cooling\" points=\"{}\" fill=\"none\" stroke=\"{COOLING}\" stroke-width=\"0.8\" stroke-dasharray=\"4 2\"/>",
                line(1.0),
                line(-1.0)
            );
        }
        let _ = writeln!(
            out,
            "<polyline class=\"fit\" points=\"{}\" fill=\"none\" stroke=\"{CURVE}\" stroke-width=\"1.5\"/>",
            line(0.0)
        );
    }
    for d in &drawn {
        write_point(&mut out, d, &x, &y, shown);
    }
    out.push_str("</g>\n");
    // Say so when every bar and the band are hidden under the markers and the line.
    let max_u = drawn
        .iter()
        .map(|d| d.u)
        .chain(curve.iter().map(|c| c.2))
        .fold(0.0, f64::max);
    if max_u > 0.0 && max_u / (yhi - ylo) * plot_h < 3.5 {
        let _ = writeln!(
            out,
            "<text class=\"u-note\" x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" fill=\"#666\">u ≤ {} {}: bars and band hidden by the markers</text>",
            LEFT + plot_w - 4.0,
            TOP + plot_h - 5.0,
            format_number(max_u, 2),
            text(&shown.unit)
        );
    }
    write_notes(&mut out, &notes);
    write_legend(&mut out, &drawn, !curve.is_empty(), h.is_some());
    out.push_str("</svg>\n");
    out
}

/// One point: its bars and its marker in a `<g class="point …">` with a tooltip.
fn write_point(
    out: &mut String,
    d: &Drawn<'_>,
    x: &impl Fn(f64) -> f64,
    y: &impl Fn(f64) -> f64,
    shown: &Shown,
) {
    let p = d.point;
    let (leg, colour) = leg_colour(p.leg);
    let (px, py) = (x(p.temperature_c), y(d.value));
    let (top, bottom) = (y(d.value + d.u), y(d.value - d.u));
    let _ = write!(
        out,
        "<g class=\"point {leg}{}\"><title>{}{leg}: {} °C, {} {}</title>\
         <line class=\"u-bar\" x1=\"{px:.1}\" y1=\"{top:.1}\" x2=\"{px:.1}\" y2=\"{bottom:.1}\" stroke=\"{colour}\"/>\
         <line x1=\"{:.1}\" y1=\"{top:.1}\" x2=\"{:.1}\" y2=\"{top:.1}\" stroke=\"{colour}\"/>\
         <line x1=\"{:.1}\" y1=\"{bottom:.1}\" x2=\"{:.1}\" y2=\"{bottom:.1}\" stroke=\"{colour}\"/>",
        if p.held_out { " held-out" } else { "" },
        if p.held_out { "held out, " } else { "" },
        plus_minus(p.temperature_c, p.u_temperature_c),
        plus_minus(d.value, d.u),
        text(&shown.unit),
        px - 2.5,
        px + 2.5,
        px - 2.5,
        px + 2.5,
    );
    let (left, right) = (
        x(p.temperature_c - p.u_temperature_c),
        x(p.temperature_c + p.u_temperature_c),
    );
    if right - left > 7.0 {
        let _ = write!(
            out,
            "<line class=\"u-t-bar\" x1=\"{left:.1}\" y1=\"{py:.1}\" x2=\"{right:.1}\" y2=\"{py:.1}\" stroke=\"{colour}\"/>"
        );
    }
    let fill = if p.held_out { "white" } else { colour };
    let _ = writeln!(
        out,
        "<circle cx=\"{px:.1}\" cy=\"{py:.1}\" r=\"3.5\" fill=\"{fill}\" stroke=\"{colour}\" stroke-width=\"1.5\"/></g>"
    );
}

fn write_notes(out: &mut String, notes: &[String]) {
    for (i, note) in notes.iter().enumerate() {
        let _ = writeln!(
            out,
            "<text class=\"note\" x=\"{:.1}\" y=\"{:.1}\" fill=\"#a04000\">{}</text>",
            LEFT + 6.0,
            TOP + 14.0 + 13.0 * i as f64,
            text(note)
        );
    }
}

/// The legend along the bottom: the legs present, held-out, the fit and its band, the
/// heating and cooling curves.
fn write_legend(out: &mut String, drawn: &[Drawn<'_>], curve: bool, hysteresis: bool) {
    /// A legend entry's symbol.
    enum Symbol {
        Dot(&'static str),
        Hollow,
        Fit,
        Legs,
    }
    let mut items = Vec::new();
    for leg in [Leg::Soak, Leg::Heating, Leg::Cooling] {
        if drawn.iter().any(|d| d.point.leg == leg) {
            let (name, colour) = leg_colour(leg);
            items.push((Symbol::Dot(colour), name));
        }
    }
    if drawn.iter().any(|d| d.point.held_out) {
        items.push((Symbol::Hollow, "held out"));
    }
    if curve {
        items.push((Symbol::Fit, "fit ± u"));
        if hysteresis {
            items.push((Symbol::Legs, "mid ± h/2"));
        }
    }
    let ly = HEIGHT - 10.0;
    let mut lx = 8.0;
    out.push_str("<g class=\"legend\">\n");
    for (symbol, label) in items {
        let _ = match symbol {
            Symbol::Dot(colour) => write!(
                out,
                "<circle cx=\"{:.1}\" cy=\"{ly}\" r=\"3.5\" fill=\"{colour}\" stroke=\"{colour}\"/>",
                lx + 6.0
            ),
            Symbol::Hollow => write!(
                out,
                "<circle cx=\"{:.1}\" cy=\"{ly}\" r=\"3.5\" fill=\"white\" stroke=\"#444\" stroke-width=\"1.5\"/>",
                lx + 6.0
            ),
            Symbol::Fit => write!(
                out,
                "<rect x=\"{lx:.1}\" y=\"{:.1}\" width=\"12\" height=\"8\" fill=\"{BAND}\" fill-opacity=\"0.28\"/>\
                 <line x1=\"{lx:.1}\" y1=\"{ly}\" x2=\"{:.1}\" y2=\"{ly}\" stroke=\"{CURVE}\" stroke-width=\"1.5\"/>",
                ly - 4.0,
                lx + 12.0
            ),
            Symbol::Legs => write!(
                out,
                "<line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{HEATING}\" stroke-dasharray=\"4 2\"/>\
                 <line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{COOLING}\" stroke-dasharray=\"4 2\"/>",
                ly - 2.0,
                lx + 12.0,
                ly - 2.0,
                ly + 2.0,
                lx + 12.0,
                ly + 2.0
            ),
        };
        let _ = writeln!(
            out,
            "<text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            lx + 16.0,
            ly + 3.5,
            text(label)
        );
        lx += 22.0 + 5.5 * label.chars().count() as f64;
    }
    out.push_str("</g>\n");
}

#[cfg(test)]
#[path = "thermal_plot_tests.rs"]
mod tests;
