//! Text for the PDF: WinAnsiEncoding of the base-14 fonts, Helvetica advance widths, and
//! line wrapping by those widths.

/// `text` split into lines at most `width` points wide (words longer than a line are cut).
pub(super) fn wrap(text: &str, width: f32, size: f32, bold: bool) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_owned()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate, size, bold) <= width {
            line = candidate;
            continue;
        }
        if !line.is_empty() {
            lines.push(std::mem::take(&mut line));
        }
        // A word wider than the line (a hash): cut it.
        let mut rest = word.to_owned();
        while text_width(&rest, size, bold) > width {
            let mut cut = 0;
            for (i, ch) in rest.char_indices() {
                let end = i + ch.len_utf8();
                if cut > 0 && text_width(&rest[..end], size, bold) > width {
                    break;
                }
                cut = end;
            }
            lines.push(rest[..cut].to_owned());
            rest = rest[cut..].to_owned();
        }
        line = rest;
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

/// Width of `text` in points (Helvetica metrics; bold taken 8 % wider, which only makes
/// wrapping more cautious).
pub(super) fn text_width(text: &str, size: f32, bold: bool) -> f32 {
    let units: u32 = winansi(text).iter().map(|&b| glyph_width(b)).sum();
    units as f32 * size / 1000.0 * if bold { 1.08 } else { 1.0 }
}

/// Helvetica advance widths (AFM, 1/1000 em) of the printable ASCII range 0x20..=0x7e.
const ASCII_WIDTHS: [u16; 95] = [
    278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278, 278, // 0x20
    556, 556, 556, 556, 556, 556, 556, 556, 556, 556, 278, 278, 584, 584, 584, 556, // 0x30
    1015, 667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667, 556, 833, 722, 778, // 0x40
    667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 278, 278, 278, 469, 556, // 0x50
    333, 556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833, 556, 556, // 0x60
    556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500, 334, 260, 334, 584, // 0x70
];

fn glyph_width(byte: u8) -> u32 {
    match byte {
        0x20..=0x7e => u32::from(ASCII_WIDTHS[usize::from(byte - 0x20)]),
        0xb0 => 400,
        0xb1 | 0xd7 => 584,
        0xb2 | 0xb3 => 333,
        0xb7 => 278,
        0x97 => 1000,
        _ => 556,
    }
}

/// `text` in WinAnsiEncoding: ASCII and Latin-1 as themselves, a few typographic characters
/// at their WinAnsi codes, Greek letters spelled out, anything else `?`.
pub fn winansi(text: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(text.len());
    for c in text.chars() {
        let code = c as u32;
        match c {
            ' '..='~' => out.push(code as u8),
            '\u{a0}'..='\u{ff}' => out.push(code as u8),
            '\u{3bc}' => out.push(0xb5),
            '—' => out.push(0x97),
            '–' => out.push(0x96),
            '−' => out.push(b'-'),
            '‘' => out.push(0x91),
            '’' => out.push(0x92),
            '“' => out.push(0x93),
            '”' => out.push(0x94),
            '…' => out.push(0x85),
            '•' => out.push(0x95),
            '⁻' => out.push(b'-'),
            _ => {
                let spelled = match c {
                    'ω' => "omega",
                    'Ω' => "Omega",
                    'χ' => "chi",
                    'φ' => "phi",
                    'σ' => "sigma",
                    'δ' => "delta",
                    'Δ' => "Delta",
                    '√' => "sqrt",
                    '≤' => "<=",
                    '≥' => ">=",
                    '→' => "->",
                    _ => "?",
                };
                out.extend_from_slice(spelled.as_bytes());
            }
        }
    }
    out
}
