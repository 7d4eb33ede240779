//! The few HTML pieces the report is made of: escaped text, numbers as a reader wants them, and
//! tables with grouped headers.

use std::fmt::Write as _;

/// `s` escaped for HTML text and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `x` with `digits` decimals; "—" when it is not a number (a metric that does not apply),
/// "∞" for an exact reconstruction.
pub fn num(x: f64, digits: usize) -> String {
    if x.is_nan() {
        "—".into()
    } else if x.is_infinite() {
        if x > 0.0 { "∞" } else { "−∞" }.into()
    } else {
        let s = format!("{x:.digits$}");
        // A typographic minus sign.
        s.replacen('-', "−", 1)
    }
}

/// A physical value with about four significant digits, in plain (not scientific) notation
/// where that stays short.
pub fn sig(x: f64) -> String {
    if !x.is_finite() {
        return num(x, 0);
    }
    let a = x.abs();
    if a == 0.0 {
        return "0".into();
    }
    if !(1e-3..1e5).contains(&a) {
        return format!("{x:.2e}").replacen('-', "−", 1);
    }
    let digits = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
    let s = format!("{x:.digits$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    s.replacen('-', "−", 1)
}

/// Seconds as a reader reads a duration.
pub fn duration(s: f64) -> String {
    if !s.is_finite() {
        "—".into()
    } else if s < 1.0 {
        format!("{:.0} ms", s * 1e3)
    } else if s < 120.0 {
        format!("{s:.1} s")
    } else if s < 7200.0 {
        format!("{:.0} min {:02.0} s", (s / 60.0).floor(), s % 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

/// Bytes with a binary unit.
pub fn bytes(n: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} B")
    } else {
        format!("{v:.1} {}", units[u])
    }
}

/// One table cell: its HTML and how it is laid out.
#[derive(Debug, Clone, Default)]
pub struct Cell {
    html: String,
    numeric: bool,
    span: usize,
    class: Option<&'static str>,
    title: Option<String>,
}

impl Cell {
    /// A cell of escaped text.
    pub fn text(s: impl AsRef<str>) -> Self {
        Self::html(esc(s.as_ref()))
    }

    /// A cell of HTML.
    pub fn html(h: impl Into<String>) -> Self {
        Self {
            html: h.into(),
            span: 1,
            ..Self::default()
        }
    }

    /// A right-aligned number with `digits` decimals.
    pub fn num(x: f64, digits: usize) -> Self {
        Self {
            numeric: true,
            ..Self::text(num(x, digits))
        }
    }

    /// A right-aligned cell of text.
    pub fn right(s: impl AsRef<str>) -> Self {
        Self {
            numeric: true,
            ..Self::text(s)
        }
    }

    /// Spanning `n` columns.
    #[must_use]
    pub fn span(mut self, n: usize) -> Self {
        self.span = n.max(1);
        self
    }

    /// With a CSS class (`best`, `muted`, `ok`, `bad`, …).
    #[must_use]
    pub fn class(mut self, c: &'static str) -> Self {
        self.class = Some(c);
        self
    }

    /// With a tooltip.
    #[must_use]
    pub fn title(mut self, t: impl Into<String>) -> Self {
        self.title = Some(t.into());
        self
    }

    fn render(&self, tag: &str, out: &mut String) {
        let mut classes: Vec<&str> = Vec::new();
        if self.numeric {
            classes.push("num");
        }
        classes.extend(self.class);
        let _ = write!(out, "<{tag}");
        if self.span > 1 {
            let _ = write!(out, r#" colspan="{}""#, self.span);
        }
        if !classes.is_empty() {
            let _ = write!(out, r#" class="{}""#, classes.join(" "));
        }
        if let Some(t) = &self.title {
            let _ = write!(out, r#" title="{}""#, esc(t));
        }
        let _ = write!(out, ">{}</{tag}>", self.html);
    }
}

/// A table: header rows (cells may span columns), body rows, an optional caption.
#[derive(Debug, Clone, Default)]
pub struct Table {
    caption: Option<String>,
    head: Vec<Vec<Cell>>,
    rows: Vec<Vec<Cell>>,
    class: Option<&'static str>,
}

impl Table {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// A caption (HTML).
    #[must_use]
    pub fn caption(mut self, html: impl Into<String>) -> Self {
        self.caption = Some(html.into());
        self
    }

    /// A CSS class for the table (`compact`, `wide`).
    #[must_use]
    pub fn class(mut self, c: &'static str) -> Self {
        self.class = Some(c);
        self
    }

    /// A header row.
    #[must_use]
    pub fn head(mut self, cells: impl IntoIterator<Item = Cell>) -> Self {
        self.head.push(cells.into_iter().collect());
        self
    }

    /// A header row of plain labels.
    #[must_use]
    pub fn labels<S: AsRef<str>>(self, labels: impl IntoIterator<Item = S>) -> Self {
        self.head(labels.into_iter().map(Cell::text))
    }

    /// A body row.
    pub fn row(&mut self, cells: impl IntoIterator<Item = Cell>) {
        self.rows.push(cells.into_iter().collect());
    }

    /// Number of body rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the table has no body row.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The table's HTML (in a scrolling wrapper, so that wide tables never widen the page).
    pub fn render(&self) -> String {
        let mut out = String::from(r#"<div class="table-wrap"><table"#);
        if let Some(c) = self.class {
            let _ = write!(out, r#" class="{c}""#);
        }
        out.push('>');
        if let Some(c) = &self.caption {
            let _ = write!(out, "<caption>{c}</caption>");
        }
        if !self.head.is_empty() {
            out.push_str("<thead>");
            for r in &self.head {
                out.push_str("<tr>");
                r.iter().for_each(|c| c.render("th", &mut out));
                out.push_str("</tr>");
            }
            out.push_str("</thead>");
        }
        out.push_str("<tbody>");
        for r in &self.rows {
            out.push_str("<tr>");
            r.iter().for_each(|c| c.render("td", &mut out));
            out.push_str("</tr>");
        }
        out.push_str("</tbody></table></div>\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped_and_numbers_read_well() {
        assert_eq!(
            esc(r#"<a href="x">&'"#),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        assert_eq!(num(f64::NAN, 1), "—");
        assert_eq!(num(-1.25, 1), "−1.2");
        assert_eq!(num(f64::INFINITY, 1), "∞");
        assert_eq!(sig(0.05), "0.05");
        assert_eq!(sig(1.0), "1");
        assert_eq!(sig(123.456), "123.5");
        assert_eq!(sig(1e5), "1.00e5");
        assert_eq!(duration(0.25), "250 ms");
        assert_eq!(duration(612.0), "10 min 12 s");
        assert_eq!(bytes(1536), "1.5 KiB");
    }

    #[test]
    fn tables_render_spans_classes_and_escaped_cells() {
        let mut t = Table::new()
            .caption("c")
            .head([Cell::text("a").span(2)])
            .labels(["x", "y"]);
        t.row([Cell::text("<b>"), Cell::num(1.0, 2).class("best")]);
        let h = t.render();
        assert!(h.contains(r#"<th colspan="2">a</th>"#), "{h}");
        assert!(h.contains("<td>&lt;b&gt;</td>"), "{h}");
        assert!(h.contains(r#"<td class="num best">1.00</td>"#), "{h}");
        assert_eq!(t.len(), 1);
    }
}
