//! Plain-text tables whose column widths come from their content, so that the columns line
//! up whatever the length of a channel name, a procedure or a status.
//!
//! Every cell starts where its column's header starts (left-aligned, two spaces between
//! columns); numbers are formatted with an explicit sign by the callers so that they line up
//! too. Widths count characters (names are printable ASCII, units use single-width symbols).

use std::fmt::Write as _;

/// A table being filled: a header row, then data rows of the same length.
#[derive(Debug, Clone)]
pub struct Table {
    indent: &'static str,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with these column headers, each line starting with `indent`.
    pub fn new(indent: &'static str, header: &[&str]) -> Self {
        Self {
            indent,
            header: header.iter().map(|h| (*h).to_owned()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row (missing cells are empty, extra cells are dropped).
    pub fn row(&mut self, cells: impl IntoIterator<Item = String>) {
        let mut cells: Vec<String> = cells.into_iter().take(self.header.len()).collect();
        cells.resize(self.header.len(), String::new());
        self.rows.push(cells);
    }

    /// Appends the table, header first, to `out`.
    pub fn render(&self, out: &mut String) {
        let mut widths: Vec<usize> = self.header.iter().map(|h| h.chars().count()).collect();
        for row in &self.rows {
            for (w, cell) in widths.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let mut line = String::from(self.indent);
            for (i, (cell, width)) in row.iter().zip(&widths).enumerate() {
                if i > 0 {
                    line.push_str("  ");
                }
                let _ = write!(line, "{cell:<width$}");
            }
            let _ = writeln!(out, "{}", line.trim_end());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_start_where_their_headers_start() {
        let mut t = Table::new("  ", &["chan", "offset", "u"]);
        t.row([
            "a_very_long_channel_name".to_owned(),
            "+1.5".into(),
            "2".into(),
        ]);
        t.row(["ax".to_owned(), "-12345.25".into(), "0.5".into()]);
        let mut out = String::new();
        t.render(&mut out);
        let lines: Vec<&str> = out.lines().collect();
        let offset = lines[0].find("offset").unwrap();
        let u = lines[0].find(" u").unwrap() + 1;
        for line in &lines[1..] {
            assert_eq!(line.as_bytes()[offset - 1], b' ', "{out}");
            assert_ne!(line.as_bytes()[offset], b' ', "{out}");
            assert_eq!(line.as_bytes()[u - 1], b' ', "{out}");
            assert_ne!(line.as_bytes()[u], b' ', "{out}");
        }
        assert_eq!(lines[1].find("+1.5"), Some(offset));
    }
}
