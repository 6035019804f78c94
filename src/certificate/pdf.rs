//! The certificate as PDF, drawn with `pdf-writer` at run time (no browser, no font files):
//! A4 pages, the base-14 fonts Helvetica and Helvetica-Bold in WinAnsiEncoding (so `±`, `µ`,
//! `°`, `²`, `·` print as themselves; other non-Latin-1 characters are transliterated, e.g.
//! `ω` → `omega`), the certificate number and "page i of n" on every page, the result tables
//! split across pages with their header repeated.
//!
//! Layout is done first (text positions from the Helvetica metrics), pages are written after,
//! when their count is known.

use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, Str, TextStr};

use super::text::{text_width, winansi, wrap};
use super::{Certificate, utc_text};

/// A4, points.
const PAGE_W: f32 = 595.0;
const PAGE_H: f32 = 842.0;
const MARGIN: f32 = 48.0;
/// First baseline below the page header.
const TOP: f32 = PAGE_H - 78.0;
/// Lowest baseline above the footer.
const BOTTOM: f32 = 64.0;
const BODY: f32 = 9.0;
const SMALL: f32 = 7.5;

const REGULAR: Name<'static> = Name(b"F1");
const BOLD: Name<'static> = Name(b"F2");

/// One drawing operation of a page.
#[derive(Debug, Clone)]
enum Op {
    Text {
        x: f32,
        y: f32,
        bold: bool,
        size: f32,
        text: Vec<u8>,
        /// RGB fill colour.
        color: (f32, f32, f32),
    },
    /// A filled grey rectangle (table header background).
    Shade { x: f32, y: f32, w: f32, h: f32 },
    /// A horizontal rule.
    Rule { x: f32, y: f32, w: f32 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Align {
    Left,
    Right,
}

/// Pages being laid out.
struct Layout {
    pages: Vec<Vec<Op>>,
    y: f32,
}

impl Layout {
    fn new() -> Self {
        Self {
            pages: vec![Vec::new()],
            y: TOP,
        }
    }

    fn new_page(&mut self) {
        self.pages.push(Vec::new());
        self.y = TOP;
    }

    /// Starts a new page unless `height` points still fit above the footer.
    fn ensure(&mut self, height: f32) {
        if self.y - height < BOTTOM {
            self.new_page();
        }
    }

    fn push(&mut self, op: Op) {
        self.pages.last_mut().expect("a page").push(op);
    }

    fn text_at(&mut self, x: f32, bold: bool, size: f32, text: &str, color: (f32, f32, f32)) {
        self.push(Op::Text {
            x,
            y: self.y,
            bold,
            size,
            text: winansi(text),
            color,
        });
    }

    /// A wrapped paragraph at `x`, `width` wide.
    fn paragraph(&mut self, x: f32, width: f32, bold: bool, size: f32, text: &str) {
        for line in wrap(text, width, size, bold) {
            self.ensure(size * 1.3);
            self.y -= size * 1.3;
            self.text_at(x, bold, size, &line, BLACK);
        }
    }

    fn heading(&mut self, text: &str) {
        self.ensure(40.0);
        self.y -= 8.0;
        self.paragraph(MARGIN, PAGE_W - 2.0 * MARGIN, true, 11.0, text);
        self.y -= 2.0;
    }

    /// `label: text` lines, the label in a column of its own.
    fn fields(&mut self, rows: &[(String, String)]) {
        let label_w = 150.0;
        for (label, text) in rows {
            let lines = wrap(text, PAGE_W - 2.0 * MARGIN - label_w, BODY, false);
            self.ensure(BODY * 1.3 * lines.len() as f32);
            self.y -= BODY * 1.3;
            self.text_at(MARGIN, true, BODY, label, BLACK);
            for (i, line) in lines.iter().enumerate() {
                if i > 0 {
                    self.y -= BODY * 1.3;
                }
                self.text_at(MARGIN + label_w, false, BODY, line, BLACK);
            }
        }
    }

    /// A table: `columns` are (header, width, alignment); cells wrap within their column;
    /// the header repeats on every page the table reaches.
    fn table(&mut self, columns: &[(&str, f32, Align)], rows: &[Vec<String>]) {
        let size = 8.0;
        let line_h = size * 1.35;
        let pad = 3.0;
        let draw_header = |layout: &mut Layout| {
            layout.ensure(line_h * 3.0);
            layout.y -= line_h;
            let total: f32 = columns.iter().map(|c| c.1).sum();
            layout.push(Op::Shade {
                x: MARGIN,
                y: layout.y - 3.0,
                w: total,
                h: line_h,
            });
            let mut x = MARGIN;
            for (header, width, align) in columns {
                let tx = aligned(x, *width, pad, header, size, true, *align);
                layout.push(Op::Text {
                    x: tx,
                    y: layout.y,
                    bold: true,
                    size,
                    text: winansi(header),
                    color: BLACK,
                });
                x += width;
            }
        };
        draw_header(self);
        let total: f32 = columns.iter().map(|c| c.1).sum();
        for row in rows {
            let cells: Vec<Vec<String>> = row
                .iter()
                .zip(columns)
                .map(|(cell, (_, width, _))| wrap(cell, width - 2.0 * pad, size, false))
                .collect();
            let lines = cells.iter().map(Vec::len).max().unwrap_or(1).max(1);
            if self.y - line_h * lines as f32 - 4.0 < BOTTOM {
                self.new_page();
                draw_header(self);
            }
            let top = self.y;
            let mut x = MARGIN;
            for (cell, (_, width, align)) in cells.iter().zip(columns) {
                for (i, line) in cell.iter().enumerate() {
                    let y = top - line_h * (i as f32 + 1.0);
                    let tx = aligned(x, *width, pad, line, size, false, *align);
                    self.push(Op::Text {
                        x: tx,
                        y,
                        bold: false,
                        size,
                        text: winansi(line),
                        color: BLACK,
                    });
                }
                x += width;
            }
            self.y = top - line_h * lines as f32;
            self.push(Op::Rule {
                x: MARGIN,
                y: self.y - 3.0,
                w: total,
            });
        }
        self.y -= 6.0;
    }
}

const BLACK: (f32, f32, f32) = (0.0, 0.0, 0.0);
const RED: (f32, f32, f32) = (0.75, 0.0, 0.0);
const GREEN: (f32, f32, f32) = (0.0, 0.4, 0.1);

/// The x of `text` in a column at `x`, `width` wide.
fn aligned(x: f32, width: f32, pad: f32, text: &str, size: f32, bold: bool, align: Align) -> f32 {
    match align {
        Align::Left => x + pad,
        Align::Right => x + width - pad - text_width(text, size, bold),
    }
}

/// The certificate as a PDF file.
pub fn render(cert: &Certificate) -> Vec<u8> {
    let layout = lay_out(cert);
    write(cert, layout.pages)
}

fn lay_out(cert: &Certificate) -> Layout {
    let mut l = Layout::new();
    let width = PAGE_W - 2.0 * MARGIN;
    l.y -= 10.0;
    l.text_at(MARGIN, true, 20.0, &cert.title, BLACK);
    l.y -= 18.0;
    l.text_at(
        MARGIN,
        false,
        11.0,
        &format!("Certificate number {}", cert.number),
        BLACK,
    );
    l.y -= 20.0;
    let color = match cert.authorization.state.as_str() {
        "authorized" => GREEN,
        _ => RED,
    };
    for line in wrap(&cert.authorization.text, width, 13.0, true) {
        l.text_at(MARGIN, true, 13.0, &line, color);
        l.y -= 16.0;
    }

    l.heading("Laboratory and device");
    l.fields(&[
        ("Laboratory".into(), cert.laboratory.clone()),
        (
            "Item".into(),
            format!("{}, model {}", cert.device.description, cert.device.model),
        ),
        ("Serial number".into(), cert.device.serial.clone()),
        ("Firmware".into(), cert.device.firmware.clone()),
        ("Board connection".into(), cert.device.board.clone()),
        ("Operator".into(), cert.device.operator.clone()),
    ]);

    l.heading("Method, dates and conditions");
    let mut rows = vec![
        ("Method".into(), cert.method.description.clone()),
        (
            "Calibration".into(),
            format!(
                "{} to {}",
                utc_text(&cert.dates.started_at),
                utc_text(&cert.dates.calibrated_at)
            ),
        ),
        (
            "Date of issue".into(),
            cert.dates
                .issued_at
                .as_deref()
                .map(utc_text)
                .unwrap_or_else(|| "not issued (draft)".into()),
        ),
    ];
    for c in &cert.conditions {
        rows.push((capitalized(&c.label), c.text.clone()));
    }
    l.fields(&rows);

    l.heading(&format!(
        "Results (expanded uncertainty U, coverage factor k = {})",
        cert.coverage_k
    ));
    l.paragraph(MARGIN, width, false, SMALL, &cert.rounding);
    for table in &cert.results {
        l.y -= 4.0;
        l.paragraph(MARGIN, width, true, BODY, &table.caption);
        let rows: Vec<Vec<String>> = table
            .rows
            .iter()
            .map(|r| {
                vec![
                    r.quantity.clone(),
                    r.value.clone(),
                    r.expanded_u.clone(),
                    r.unit.clone(),
                ]
            })
            .collect();
        l.table(
            &[
                ("quantity", 150.0, Align::Left),
                ("value", 130.0, Align::Right),
                ("U (k = 2)", 110.0, Align::Right),
                ("unit", 109.0, Align::Left),
            ],
            &rows,
        );
    }

    l.heading("Traceability of the references");
    let rows: Vec<Vec<String>> = cert
        .references
        .iter()
        .map(|r| {
            vec![
                r.quantity.clone(),
                r.instrument.clone(),
                r.certificate.clone(),
                r.value.clone(),
                r.u.clone(),
            ]
        })
        .collect();
    l.table(
        &[
            ("quantity", 120.0, Align::Left),
            ("instrument", 140.0, Align::Left),
            ("certificate", 85.0, Align::Left),
            ("value", 77.0, Align::Left),
            ("u (k = 1)", 77.0, Align::Left),
        ],
        &rows,
    );

    l.heading("Decision rule and verification");
    l.paragraph(MARGIN, width, false, BODY, &cert.decision_rule);
    l.y -= 4.0;
    if cert.checks.is_empty() {
        l.paragraph(
            MARGIN,
            width,
            false,
            BODY,
            "No verification result with limits was recorded.",
        );
    } else {
        let rows: Vec<Vec<String>> = cert
            .checks
            .iter()
            .map(|c| {
                vec![
                    c.quantity.clone(),
                    c.value.clone(),
                    c.expanded_u.clone(),
                    c.limits.clone(),
                    c.unit.clone(),
                    c.verdict.clone(),
                ]
            })
            .collect();
        l.table(
            &[
                ("check", 160.0, Align::Left),
                ("value", 70.0, Align::Right),
                ("U (k = 2)", 62.0, Align::Right),
                ("limits", 110.0, Align::Left),
                ("unit", 52.0, Align::Left),
                ("verdict", 45.0, Align::Left),
            ],
            &rows,
        );
    }

    l.heading("Record and authorization");
    let mut rows = vec![
        ("Software".into(), cert.software_version.clone()),
        ("Record".into(), format!("run {}", cert.record.run_id)),
    ];
    if let Some(id) = cert.record.channel_set_id {
        rows.push(("Channel set".into(), id.to_string()));
    }
    for s in &cert.record.sensor_sets {
        rows.push((capitalized(&s.label), s.text.clone()));
    }
    rows.push(("SHA-256".into(), cert.sha256.clone()));
    rows.push(("Hash definition".into(), cert.hash_definition.clone()));
    rows.push(("Authorization".into(), cert.authorization.text.clone()));
    l.fields(&rows);
    l
}

fn capitalized(text: &str) -> String {
    let mut chars = text.chars();
    match chars.next() {
        Some(first) => first.to_uppercase().chain(chars).collect(),
        None => String::new(),
    }
}

/// Writes the laid-out pages with their headers and footers.
fn write(cert: &Certificate, pages: Vec<Vec<Op>>) -> Vec<u8> {
    let mut pdf = Pdf::new();
    let catalog = Ref::new(1);
    let tree = Ref::new(2);
    let regular = Ref::new(3);
    let bold = Ref::new(4);
    let info = Ref::new(5);
    let first_page = 6;
    let n = pages.len() as i32;
    let page_ref = |i: i32| Ref::new(first_page + 2 * i);
    let content_ref = |i: i32| Ref::new(first_page + 2 * i + 1);
    pdf.catalog(catalog).pages(tree);
    pdf.pages(tree).kids((0..n).map(page_ref)).count(n);
    pdf.type1_font(regular)
        .base_font(Name(b"Helvetica"))
        .encoding_predefined(Name(b"WinAnsiEncoding"));
    pdf.type1_font(bold)
        .base_font(Name(b"Helvetica-Bold"))
        .encoding_predefined(Name(b"WinAnsiEncoding"));
    let title = format!("{} {}", cert.title, cert.number);
    pdf.document_info(info)
        .title(TextStr(&title))
        .producer(TextStr(&cert.software_version));
    for (i, ops) in pages.into_iter().enumerate() {
        let i = i as i32;
        let mut page = pdf.page(page_ref(i));
        page.media_box(Rect::new(0.0, 0.0, PAGE_W, PAGE_H))
            .parent(tree)
            .contents(content_ref(i));
        page.resources()
            .fonts()
            .pair(REGULAR, regular)
            .pair(BOLD, bold);
        page.finish();
        let mut content = Content::new();
        let mut all = page_frame(cert, i + 1, n);
        all.extend(ops);
        for op in all {
            draw(&mut content, op);
        }
        pdf.stream(content_ref(i), &content.finish());
    }
    pdf.finish()
}

/// The header and footer of page `i` of `n`.
fn page_frame(cert: &Certificate, i: i32, n: i32) -> Vec<Op> {
    let header = format!("{} {}", cert.title, cert.number);
    let page = format!("page {i} of {n}");
    let draft = cert.authorization.state != "authorized";
    let mut ops = vec![
        Op::Text {
            x: MARGIN,
            y: PAGE_H - 36.0,
            bold: true,
            size: BODY,
            text: winansi(&header),
            color: BLACK,
        },
        Op::Text {
            x: PAGE_W - MARGIN - text_width(&page, BODY, false),
            y: PAGE_H - 36.0,
            bold: false,
            size: BODY,
            text: winansi(&page),
            color: BLACK,
        },
        Op::Rule {
            x: MARGIN,
            y: PAGE_H - 42.0,
            w: PAGE_W - 2.0 * MARGIN,
        },
        Op::Rule {
            x: MARGIN,
            y: 44.0,
            w: PAGE_W - 2.0 * MARGIN,
        },
        Op::Text {
            x: MARGIN,
            y: 34.0,
            bold: false,
            size: SMALL,
            text: winansi(&format!(
                "{} · run {} · SHA-256 {}…",
                cert.software_version,
                cert.record.run_id,
                &cert.sha256[..cert.sha256.len().min(16)]
            )),
            color: BLACK,
        },
    ];
    if draft {
        let text = if cert.authorization.state == "invalid" {
            "INVALID"
        } else {
            "DRAFT - not authorized"
        };
        ops.push(Op::Text {
            x: PAGE_W - MARGIN - text_width(text, BODY, true),
            y: 34.0,
            bold: true,
            size: BODY,
            text: winansi(text),
            color: RED,
        });
    }
    ops
}

fn draw(content: &mut Content, op: Op) {
    match op {
        Op::Text {
            x,
            y,
            bold,
            size,
            text,
            color,
        } => {
            content.set_fill_rgb(color.0, color.1, color.2);
            content.begin_text();
            content.set_font(if bold { BOLD } else { REGULAR }, size);
            content.next_line(x, y);
            content.show(Str(&text));
            content.end_text();
        }
        Op::Shade { x, y, w, h } => {
            content.set_fill_rgb(0.9, 0.9, 0.9);
            content.rect(x, y, w, h);
            content.fill_nonzero();
        }
        Op::Rule { x, y, w } => {
            content.set_stroke_rgb(0.6, 0.6, 0.6);
            content.set_line_width(0.4);
            content.move_to(x, y);
            content.line_to(x + w, y);
            content.stroke();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn winansi_keeps_the_signs_of_the_certificate() {
        assert_eq!(winansi("± µ° m/s²"), b"\xb1 \xb5\xb0 m/s\xb2".to_vec());
        assert_eq!(winansi("ω — x"), b"omega \x97 x".to_vec());
    }

    #[test]
    fn wrap_respects_the_width_and_cuts_long_words() {
        let lines = wrap(&"a".repeat(300), 100.0, 9.0, false);
        assert!(lines.len() > 1);
        assert!(lines.iter().all(|l| text_width(l, 9.0, false) <= 100.0));
        assert_eq!(lines.concat(), "a".repeat(300));
        assert_eq!(wrap("two words", 500.0, 9.0, false), vec!["two words"]);
    }
}
