//! The drawing of a prompt: the block in the orientation the operator is asked for, seen
//! from above the north-east, with its body axes and the local vertical
//! (`web/templates/block.svg` draws what [`drawing`] computes).
//!
//! Frames: the block's axes in NED are the rows of C_b←n (C_n←b = C_b←nᵀ, so block axis i
//! is C_b←nᵀ eᵢ = row i). The view is an isometric projection of (north, east, up):
//! screen x = (east − north)·cos 30°, screen y = (north + east)·sin 30° − up (SVG y points
//! down), scaled to the picture.

use serde::Serialize;

/// Half the block's size along X, Y, Z (drawing units): unequal, so faces can be told apart.
const HALF: [f64; 3] = [1.0, 0.7, 0.45];
/// Length of the drawn body axes from the centre (drawing units).
const AXIS: f64 = 1.7;
/// Pixels per drawing unit, and the picture's centre.
const SCALE: f64 = 70.0;
const CENTER: (f64, f64) = (160.0, 160.0);

/// A line of the drawing, pixels.
#[derive(Debug, Clone, Serialize)]
pub struct Line {
    /// From.
    pub x1: f64,
    /// From.
    pub y1: f64,
    /// To.
    pub x2: f64,
    /// To.
    pub y2: f64,
}

/// A labelled arrow (a body axis or the vertical).
#[derive(Debug, Clone, Serialize)]
pub struct Arrow {
    /// The shaft.
    pub line: Line,
    /// Label ("+X", "up").
    pub label: String,
    /// Where the label goes, pixels.
    pub lx: f64,
    /// Where the label goes, pixels.
    pub ly: f64,
    /// CSS colour.
    pub colour: &'static str,
    /// Whether the arrow points away from the viewer (drawn dashed).
    pub behind: bool,
}

/// What `block.svg` draws.
#[derive(Debug, Clone, Serialize)]
pub struct Drawing {
    /// The box's twelve edges.
    pub edges: Vec<Line>,
    /// The three body axes (+X, +Y, +Z), then the local vertical (up, against gravity).
    pub arrows: Vec<Arrow>,
    /// One line saying what is drawn, for screen readers.
    pub title: String,
}

/// (north, east, down) → pixels.
fn project(ned: [f64; 3]) -> (f64, f64) {
    let (n, e, up) = (ned[0], ned[1], -ned[2]);
    let c = 30f64.to_radians();
    let x = (e - n) * c.cos();
    let y = (n + e) * c.sin() - up;
    (CENTER.0 + SCALE * x, CENTER.1 + SCALE * y)
}

/// Toward the viewer: the view direction (from the scene to the eye) is north-east and up.
fn toward_viewer(ned: [f64; 3]) -> f64 {
    let eye = [1.0, 1.0, -1.0];
    ned.iter().zip(eye).map(|(a, b)| a * b).sum()
}

fn line(a: [f64; 3], b: [f64; 3]) -> Line {
    let (x1, y1) = project(a);
    let (x2, y2) = project(b);
    Line { x1, y1, x2, y2 }
}

fn arrow(direction: [f64; 3], label: &str, colour: &'static str) -> Arrow {
    let tip = direction.map(|c| c * AXIS);
    let label_at = direction.map(|c| c * (AXIS + 0.3));
    let (lx, ly) = project(label_at);
    Arrow {
        line: line([0.0; 3], tip),
        label: label.to_owned(),
        lx,
        ly,
        colour,
        behind: toward_viewer(direction) < -1e-9,
    }
}

/// The drawing of the block at C_b←n = `c_block_from_ned` (rows), with `title`.
pub fn drawing(c_block_from_ned: &[[f64; 3]; 3], title: String) -> Drawing {
    // Block axis i in NED: row i.
    let axis = |i: usize| c_block_from_ned[i];
    let corner = |signs: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|k| (0..3).map(|i| signs[i] * HALF[i] * axis(i)[k]).sum())
    };
    let mut edges = Vec::with_capacity(12);
    for i in 0..3 {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        for sj in [-1.0, 1.0] {
            for sk in [-1.0, 1.0] {
                let mut a = [0.0; 3];
                let mut b = [0.0; 3];
                a[i] = -1.0;
                b[i] = 1.0;
                a[j] = sj;
                b[j] = sj;
                a[k] = sk;
                b[k] = sk;
                edges.push(line(corner(a), corner(b)));
            }
        }
    }
    let colours = ["#c0392b", "#1e8449", "#2471a3"];
    let mut arrows: Vec<Arrow> = ["+X", "+Y", "+Z"]
        .iter()
        .enumerate()
        .map(|(i, label)| arrow(axis(i), label, colours[i]))
        .collect();
    arrows.push(arrow([0.0, 0.0, -1.0], "up (against g)", "#444"));
    Drawing {
        edges,
        arrows,
        title,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_up_puts_the_z_arrow_on_the_vertical() {
        // Level, Z up, X north: C_b←n = diag(1, −1, −1).
        let d = drawing(
            &[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            "z up".into(),
        );
        let (z, up) = (&d.arrows[2].line, &d.arrows[3].line);
        assert!((z.x2 - up.x2).abs() < 1e-9 && (z.y2 - up.y2).abs() < 1e-9);
        assert!(z.y2 < z.y1, "up is up on the screen");
        assert_eq!(d.edges.len(), 12);
        // X north points toward a viewer in the north-east.
        assert!(!d.arrows[0].behind);
        // Y points west: away.
        assert!(d.arrows[1].behind);
    }
}
