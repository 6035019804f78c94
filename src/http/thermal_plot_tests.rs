//! Unit tests of the thermal parameter plot ([`super`]): what a model with heating, cooling,
//! soak and held-out points draws, and that bad numbers are skipped, not fatal.

use super::*;
use strapcal_procedures::thermal::{
    Hysteresis, OrderChoice, THERMAL_MODEL_VERSION, ThermalParameter,
};

/// One parameter b = c0 + c1·(T − 20) (+ h·s) in m/s², range −40…60 °C.
fn model(hysteresis: Option<Hysteresis>) -> ThermalModel {
    let p = 2 + hysteresis.as_ref().map_or(0, Hysteresis::terms);
    let variances = [1e-10, 1e-14, 1e-12, 1e-16];
    ThermalModel {
        version: THERMAL_MODEL_VERSION,
        t0_c: 20.0,
        range_c: [-40.0, 60.0],
        margin_c: 0.0,
        order_choice: OrderChoice::Fixed(1),
        parameters: vec![ThermalParameter {
            name: "b_x".into(),
            unit: "m/s²".into(),
            order: 1,
            coefficients: vec![0.01, 2e-5],
            u_coefficients: vec![1e-5, 1e-7],
            hysteresis,
            order_scores: Vec::new(),
        }],
        covariance: (0..p)
            .map(|r| {
                (0..p)
                    .map(|c| if r == c { variances[r] } else { 0.0 })
                    .collect()
            })
            .collect(),
        chi_squared: 1.0,
        degrees_of_freedom: 3,
        birge_ratio: 1.0,
        excess_scatter: false,
        passes: 1,
        shared_covariance: Some(vec![vec![4e-10]]),
        shared_u_temperature_c: 0.0,
    }
}

fn point(t: f64, leg: Leg, held_out: bool) -> ThermalPoint {
    ThermalPoint {
        temperature_c: t,
        u_temperature_c: 0.05,
        values: vec![0.01 + 2e-5 * (t - 20.0)],
        covariance: vec![vec![1e-10]],
        leg,
        held_out,
    }
}

fn points() -> Vec<ThermalPoint> {
    vec![
        point(-40.0, Leg::Heating, false),
        point(0.0, Leg::Heating, false),
        point(10.0, Leg::Heating, true),
        point(60.0, Leg::Soak, false),
        point(30.0, Leg::Cooling, false),
        point(-20.0, Leg::Cooling, false),
    ]
}

fn accel_b() -> Shown {
    shown("accelerometer", "b_x", "m/s²")
}

#[test]
fn legs_have_their_colours_held_out_points_are_hollow_and_the_fit_has_its_band() {
    let h = Hysteresis {
        value: 3e-5,
        u: 1e-6,
        higher: Vec::new(),
        u_higher: Vec::new(),
    };
    let svg = thermal_svg(
        "SB-1 run 4",
        &model(Some(h.clone())),
        &points(),
        0,
        &accel_b(),
    );
    let filled = |colour: &str| {
        svg.matches(&format!(
            "r=\"3.5\" fill=\"{colour}\" stroke=\"{colour}\" stroke-width=\"1.5\""
        ))
        .count()
    };
    // Two fitted heating points, two cooling, one soak; the held-out one hollow.
    assert_eq!(filled(HEATING), 2, "{svg}");
    assert_eq!(filled(COOLING), 2, "{svg}");
    assert_eq!(filled(SOAK), 1, "{svg}");
    assert_eq!(
        svg.matches(&format!(
            "fill=\"white\" stroke=\"{HEATING}\" stroke-width=\"1.5\""
        ))
        .count(),
        1,
        "{svg}"
    );
    assert_eq!(svg.matches("class=\"point heating held-out\"").count(), 1);
    assert_eq!(svg.matches("class=\"u-bar\"").count(), 6);
    assert!(svg.contains("<polyline class=\"fit\""), "{svg}");
    assert!(svg.contains("<polygon class=\"band\""), "{svg}");
    assert!(svg.contains("class=\"fit-heating\"") && svg.contains("class=\"fit-cooling\""));
    // h is printed in the shown unit (mg) with its u; the axes are labelled with units.
    assert!(svg.contains("h = 0.00306 ± 0.00010 mg"), "{svg}");
    assert!(svg.contains("bias [mg]") && svg.contains("temperature [°C]"));
    assert!(svg.matches("class=\"x-tick\"").count() >= 3);
    assert!(svg.matches("class=\"y-tick\"").count() >= 3);
    // The legend names what is drawn.
    for label in [
        ">soak<",
        ">heating<",
        ">cooling<",
        ">held out<",
        ">fit ± u<",
    ] {
        assert!(svg.contains(label), "{label}: {svg}");
    }
    assert!(!svg.contains("class=\"note\""), "{svg}");
    // u of 1e-5 m/s² on a 2 mg swing: the bars hide under the markers, and the plot says so.
    assert!(svg.contains("class=\"u-note\""), "{svg}");
    let mut wide = points();
    for p in &mut wide {
        p.covariance[0][0] = 1e-8;
    }
    let svg = thermal_svg("", &model(Some(h.clone())), &wide, 0, &accel_b());
    assert!(!svg.contains("class=\"u-note\""), "{svg}");
    // A hysteresis that changes with T: h at T₀ is printed and says so, and the leg curves
    // part as h(T) = h0 + h1·(T − T₀) grows (zero at T = 20 − 3e-5/1e-6 = −10 °C).
    let changing = Hysteresis {
        higher: vec![1e-6],
        u_higher: vec![1e-8],
        ..h
    };
    let svg = thermal_svg("", &model(Some(changing)), &points(), 0, &accel_b());
    assert!(
        svg.contains("h(T₀) = 0.00306 ± 0.00010 mg (heating − cooling, changing with T)"),
        "{svg}"
    );
    let first_point = |class: &str| -> (f64, f64) {
        let at = svg.find(&format!("class=\"{class}\" points=\"")).unwrap();
        let rest = &svg[at..];
        let start = rest.find("points=\"").unwrap() + 8;
        let xy = rest[start..].split(' ').next().unwrap();
        let (x, y) = xy.split_once(',').unwrap();
        (x.parse().unwrap(), y.parse().unwrap())
    };
    // At −40 °C h = 3e-5 − 60e-6 = −3e-5 m/s²: the heating curve (mid + h/2) lies below the
    // cooling one there, i.e. at the larger SVG y.
    let (xh, yh) = first_point("fit-heating");
    let (xc, yc) = first_point("fit-cooling");
    assert_eq!(xh, xc);
    assert!(yh > yc, "heating {yh} cooling {yc}");
}

#[test]
fn the_band_is_the_models_own_u_with_the_shared_covariance() {
    let m = model(None);
    let svg = thermal_svg("", &m, &points(), 0, &accel_b());
    assert!(!svg.contains("fit-heating"), "no hysteresis, no leg curves");
    assert!(!svg.contains("h = "));
    // At T0 the band's half width is √(C00 + shared) = √5e-10 m/s², in mg.
    let e = m.evaluate(20.0).unwrap();
    assert!((e.u[0] - 5e-10f64.sqrt()).abs() < 1e-15, "{:?}", e.u);
}

#[test]
fn non_finite_numbers_are_skipped_with_a_note() {
    let mut pts = points();
    pts[1].values[0] = f64::NAN;
    pts[3].covariance[0][0] = f64::INFINITY;
    pts[4].temperature_c = f64::NEG_INFINITY;
    let svg = thermal_svg("", &model(None), &pts, 0, &accel_b());
    assert_eq!(svg.matches("class=\"u-bar\"").count(), 3, "{svg}");
    assert!(svg.contains("3 point(s) not drawn: not finite"), "{svg}");
    assert!(!svg.contains("NaN") && !svg.contains("inf"), "{svg}");

    // A model whose coefficients are not finite: no curve, a note, the points still drawn.
    let mut m = model(None);
    m.parameters[0].coefficients[1] = f64::NAN;
    let svg = thermal_svg("", &m, &points(), 0, &accel_b());
    assert!(svg.contains("fitted curve not drawn"), "{svg}");
    assert!(!svg.contains("class=\"fit\""), "{svg}");
    assert_eq!(svg.matches("class=\"u-bar\"").count(), 6, "{svg}");

    // Nothing finite at all, and a parameter index the model does not have.
    let mut bad = points();
    for p in &mut bad {
        p.values[0] = f64::NAN;
    }
    let svg = thermal_svg("", &m, &bad, 0, &accel_b());
    assert!(
        svg.contains("nothing to draw") && svg.ends_with("</svg>\n"),
        "{svg}"
    );
    let svg = thermal_svg("", &m, &bad, 7, &accel_b());
    assert!(svg.contains("no parameter #7"), "{svg}");
}

#[test]
fn a_tiny_spread_on_a_large_value_is_shown_relative_to_t0() {
    // A gain: 1 + 0.0123 with a 1e-9/°C slope, shown as gain − 1 in ppm (12300 ppm ± tiny).
    let mut m = model(None);
    m.parameters[0].name = "ax.gain".into();
    m.parameters[0].unit = "1".into();
    m.parameters[0].coefficients = vec![1.0123, 1e-9];
    m.covariance = vec![vec![1e-20, 0.0], vec![0.0, 1e-26]];
    m.shared_covariance = None;
    let pts: Vec<ThermalPoint> = points()
        .into_iter()
        .map(|mut p| {
            p.values[0] = 1.0123 + 1e-9 * (p.temperature_c - 20.0);
            p.covariance[0][0] = 1e-20;
            p
        })
        .collect();
    let s = shown("channels", "ax.gain", "1");
    assert_eq!((s.unit.as_str(), s.quantity.as_str()), ("ppm", "gain − 1"));
    let svg = thermal_svg("", &m, &pts, 0, &s);
    assert!(
        svg.contains("relative to 12300.00 ppm at T₀ = 20 °C"),
        "{svg}"
    );
    assert!(svg.contains("Δ gain − 1 from T₀ [ppm]"), "{svg}");
}

#[test]
fn names_are_escaped_and_units_follow_the_device_page() {
    assert_eq!(shown("channels", "ax.offset_v", "V").unit, "µV");
    assert_eq!(shown("accelerometer", "S_xy", "1").unit, "mrad");
    assert_eq!(shown("gyro", "b_z", "rad/s").unit, "°/h");
    let other = shown("gyro", "<weird>", "u&v");
    assert_eq!((other.unit.as_str(), other.scale), ("u&v", 1.0));
    let mut m = model(None);
    m.parameters[0].name = "<weird>".into();
    let svg = thermal_svg("<ctx>", &m, &points(), 0, &other);
    assert!(
        svg.contains("&lt;weird&gt;") && svg.contains("&lt;ctx&gt;"),
        "{svg}"
    );
    assert!(svg.contains("u&amp;v") && !svg.contains("<weird>"), "{svg}");
}

#[test]
fn ticks_are_round_and_labelled_for_their_step() {
    let t = ticks(-42.0, 63.0);
    let labels: Vec<&str> = t.iter().map(|(_, l)| l.as_str()).collect();
    assert_eq!(labels, ["-40", "-20", "0", "20", "40", "60"]);
    let t = ticks(0.00012, 0.00018);
    assert!(t.iter().all(|(_, l)| l.contains('e')), "{t:?}");
    assert!(ticks(1.0, 1.0).is_empty());
}

#[test]
fn plus_minus_rounds_the_value_to_its_uncertainty() {
    assert_eq!(plus_minus(0.0030591, 1.0197e-4), "0.00306 ± 0.00010");
    assert_eq!(plus_minus(25.0312, 0.05), "25.031 ± 0.050");
    assert_eq!(plus_minus(12345.6, 230.0), "12346 ± 230");
    assert_eq!(plus_minus(3.06e-9, 1e-10), "(3.06 ± 0.10)e-9");
}
