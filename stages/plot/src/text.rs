//! Text: the font stack, sizes, a width estimate for layout, escaping and number formatting.

use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontFamily, FontStyle, FontTransform, IntoFont, RGBColor, TextStyle};

/// The font stack written into every `<text>`; layout assumes the widest of them (DejaVu Sans).
pub(crate) const FONT: &str = "Helvetica, Arial, DejaVu Sans, Liberation Sans, sans-serif";

/// Font sizes in CSS pixels. plotters writes `font-size` as its size / 1.24, so each is chosen to
/// survive that division exactly (13 and 15 do not).
pub(crate) const TITLE: u32 = 16;
pub(crate) const LABEL: u32 = 14;
pub(crate) const TICK: u32 = 12;
pub(crate) const SMALL: u32 = 11;
pub(crate) const NOTE: u32 = 10;

pub(crate) const INK: RGBColor = RGBColor(0, 0, 0);
pub(crate) const GREY: RGBColor = RGBColor(90, 90, 90);

/// A text style of `px` CSS pixels anchored at `(h, v)`.
pub(crate) fn style(px: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    (FontFamily::Name(FONT), f64::from(px) * 1.24)
        .into_font()
        .color(&INK)
        .pos(Pos::new(h, v))
}

/// [`style`] in bold.
pub(crate) fn bold(px: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    (
        FontFamily::Name(FONT),
        f64::from(px) * 1.24,
        FontStyle::Bold,
    )
        .into_font()
        .color(&INK)
        .pos(Pos::new(h, v))
}

/// [`style`] rotated to read upwards.
pub(crate) fn upward(px: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    style(px, h, v).transform(FontTransform::Rotate270)
}

/// [`style`] in grey italics, for notes.
pub(crate) fn note(px: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    (
        FontFamily::Name(FONT),
        f64::from(px) * 1.24,
        FontStyle::Italic,
    )
        .into_font()
        .color(&GREY)
        .pos(Pos::new(h, v))
}

/// A generous estimate of the width of `s` at `px` pixels in DejaVu Sans (per-character classes
/// of its advance widths, in em).
pub(crate) fn width(s: &str, px: u32) -> i32 {
    let em: f64 = s
        .chars()
        .map(|c| match c {
            'i' | 'j' | 'l' | '.' | ',' | ':' | ';' | '\'' | '|' | '!' | ' ' | 'I' => 0.34,
            'f' | 't' | 'r' | '(' | ')' | '[' | ']' | '-' | '/' => 0.42,
            'm' | 'w' | 'M' | 'W' | '—' | '%' => 0.98,
            '0'..='9' => 0.64,
            'A'..='Z' | '−' | '+' | '=' | '×' | '<' | '>' => 0.78,
            _ if c.is_ascii() => 0.62,
            // Superscripts, Greek letters and the like.
            _ => 0.7,
        })
        .sum();
    (em * f64::from(px)).ceil() as i32
}

/// The widest of `labels` by [`width`].
pub(crate) fn max_width<'a>(labels: impl IntoIterator<Item = &'a String>, px: u32) -> i32 {
    labels.into_iter().map(|l| width(l, px)).max().unwrap_or(0)
}

/// XML-escape `s` for an attribute or text node.
pub(crate) fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// `n` as superscript digits (with a superscript minus).
pub(crate) fn superscript(n: i32) -> String {
    let digits = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut s = String::new();
    if n < 0 {
        s.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        s.push(digits[c as usize - '0' as usize]);
    }
    s
}

/// The fewest decimals (at most 8) that write every value exactly to 1e-6 of its scale.
fn decimals(values: &[f64]) -> usize {
    (0..=8)
        .find(|&d| {
            let p = 10f64.powi(d as i32);
            values
                .iter()
                .all(|v| ((v * p) - (v * p).round()).abs() < 1e-6 * p.max(1.0))
        })
        .unwrap_or(8)
}

/// Labels for linear tick values: fixed decimals shared by all, or a shared power of ten
/// (`2×10⁻⁴`) when the values are very large or very small.
pub(crate) fn tick_labels(values: &[f64]) -> Vec<String> {
    let big = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if big == 0.0 || (1e-3..1e5).contains(&big) {
        let d = decimals(values);
        return values.iter().map(|v| fixed(*v, d)).collect();
    }
    let e = big.log10().floor() as i32;
    let p = 10f64.powi(e);
    let mantissas: Vec<f64> = values.iter().map(|v| v / p).collect();
    let d = decimals(&mantissas);
    mantissas
        .iter()
        .map(|m| {
            if *m == 0.0 {
                "0".to_owned()
            } else {
                format!("{}×10{}", fixed(*m, d), superscript(e))
            }
        })
        .collect()
}

/// A label for a tick on a logarithmic axis: plain for moderate values, `10ⁿ` otherwise.
pub(crate) fn log_tick_label(v: f64) -> String {
    if (1e-3..1e5).contains(&v) {
        fixed(v, decimals(&[v]))
    } else {
        let e = v.log10().round() as i32;
        let m = v / 10f64.powi(e);
        if (m - 1.0).abs() < 1e-9 {
            format!("10{}", superscript(e))
        } else {
            format!("{}×10{}", fixed(m, decimals(&[m])), superscript(e))
        }
    }
}

/// `v` with `d` decimals, with a true minus sign and no negative zero.
pub(crate) fn fixed(v: f64, d: usize) -> String {
    let s = format!("{v:.d$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_owned()
    } else if let Some(rest) = s.strip_prefix('-') {
        format!("−{rest}")
    } else {
        s
    }
}

/// A value for a label: `sig` significant digits, no trailing noise, `n/a` when not finite.
pub(crate) fn value(v: f64, sig: usize) -> String {
    if !v.is_finite() {
        return "n/a".to_owned();
    }
    if v == 0.0 {
        return "0".to_owned();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-3..5).contains(&mag) {
        let p = 10f64.powi(mag);
        return format!(
            "{}×10{}",
            fixed(v / p, sig.saturating_sub(1)),
            superscript(mag)
        );
    }
    let d = (sig as i32 - 1 - mag).max(0) as usize;
    fixed(v, d)
}

/// [`value`] without trailing zeros, for prose (notes).
pub(crate) fn short(v: f64, sig: usize) -> String {
    let s = value(v, sig);
    match s.split_once('×') {
        Some((m, e)) if m.contains('.') => {
            format!("{}×{e}", m.trim_end_matches('0').trim_end_matches('.'))
        }
        None if s.contains('.') => s.trim_end_matches('0').trim_end_matches('.').to_owned(),
        _ => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_share_decimals_and_use_powers_of_ten_at_extreme_scales() {
        assert_eq!(
            tick_labels(&[0.0, 0.5, 1.0, 1.5]),
            ["0.0", "0.5", "1.0", "1.5"]
        );
        assert_eq!(tick_labels(&[0.0, 0.25, 0.5]), ["0.00", "0.25", "0.50"]);
        assert_eq!(tick_labels(&[-10.0, 0.0, 10.0]), ["−10", "0", "10"]);
        assert_eq!(tick_labels(&[0.0, 2e-4, 4e-4]), ["0", "2×10⁻⁴", "4×10⁻⁴"]);
        assert_eq!(tick_labels(&[1e5, 2e5]), ["1×10⁵", "2×10⁵"]);
        assert_eq!(log_tick_label(100.0), "100");
        assert_eq!(log_tick_label(1e6), "10⁶");
        assert_eq!(log_tick_label(0.5), "0.5");
    }

    #[test]
    fn values_keep_significant_digits() {
        assert_eq!(value(35.312, 3), "35.3");
        assert_eq!(value(0.91234, 3), "0.912");
        assert_eq!(value(-0.004, 2), "−0.0040");
        assert_eq!(value(123456.0, 3), "1.23×10⁵");
        assert_eq!(value(f64::NAN, 3), "n/a");
        assert_eq!(short(4.0, 3), "4");
        assert_eq!(short(0.250, 3), "0.25");
        assert_eq!(short(120000.0, 3), "1.2×10⁵");
    }
}
