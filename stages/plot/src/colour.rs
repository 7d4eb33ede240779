//! Colour maps (perceptual, from d3-scale-chromatic via `colorous`) and the series palette.

use plotters::style::RGBColor;

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb`.
    #[must_use]
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }

    pub(crate) fn plotters(self) -> RGBColor {
        RGBColor(self.0, self.1, self.2)
    }
}

impl From<colorous::Color> for Rgb {
    fn from(c: colorous::Color) -> Self {
        Self(c.r, c.g, c.b)
    }
}

/// A continuous colour map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Colormap {
    /// Sequential, perceptually uniform, colour-blind safe (the default).
    #[default]
    Viridis,
    /// Sequential, perceptually uniform, black → purple → cream.
    Magma,
    /// Sequential, perceptually uniform, black → red → yellow.
    Inferno,
    /// Sequential, optimised for colour-vision deficiency (blue → yellow).
    Cividis,
    /// Sequential grey scale, black → white (radiographs).
    Greys,
    /// Diverging blue → white → red (ColorBrewer RdBu reversed): negative blue, positive red.
    BlueRed,
    /// Diverging purple → white → orange (ColorBrewer PuOr).
    PurpleOrange,
}

impl Colormap {
    /// Whether the map is diverging (meant for a range symmetric about a centre).
    #[must_use]
    pub fn is_diverging(self) -> bool {
        matches!(self, Self::BlueRed | Self::PurpleOrange)
    }

    /// The colour at `t` in `[0, 1]` (clamped; NaN gives the low end).
    #[must_use]
    pub fn at(self, t: f64) -> Rgb {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        match self {
            Self::Viridis => colorous::VIRIDIS.eval_continuous(t).into(),
            Self::Magma => colorous::MAGMA.eval_continuous(t).into(),
            Self::Inferno => colorous::INFERNO.eval_continuous(t).into(),
            Self::Cividis => colorous::CIVIDIS.eval_continuous(t).into(),
            Self::Greys => colorous::GREYS.eval_continuous(1.0 - t).into(),
            Self::BlueRed => colorous::RED_BLUE.eval_continuous(1.0 - t).into(),
            Self::PurpleOrange => colorous::PURPLE_ORANGE.eval_continuous(1.0 - t).into(),
        }
    }

    /// The colour of non-finite values, and its name for notes: one no level of the map has.
    #[must_use]
    pub fn missing(self) -> (Rgb, &'static str) {
        match self {
            Self::Greys => (Rgb(214, 39, 40), "red"),
            _ => (Rgb(150, 150, 150), "grey"),
        }
    }

    /// [`LEVELS`] colours sampled at the centres of equal bins of `[0, 1]`.
    pub(crate) fn levels(self) -> Vec<Rgb> {
        (0..LEVELS)
            .map(|i| self.at((i as f64 + 0.5) / LEVELS as f64))
            .collect()
    }
}

/// Colour levels of an embedded raster; index `LEVELS` is the missing colour.
pub(crate) const LEVELS: usize = 255;

/// Okabe & Ito's colour-blind-safe palette (2008), reordered for lines on white (yellow last).
const OKABE_ITO: [Rgb; 8] = [
    Rgb(0, 114, 178),   // blue
    Rgb(213, 94, 0),    // vermillion
    Rgb(0, 158, 115),   // bluish green
    Rgb(204, 121, 167), // reddish purple
    Rgb(230, 159, 0),   // orange
    Rgb(86, 180, 233),  // sky blue
    Rgb(0, 0, 0),       // black
    Rgb(240, 228, 66),  // yellow
];

/// The `i`-th colour of the series palette (Okabe–Ito, then Tableau 10 for more than eight).
pub(crate) fn series_colour(i: usize) -> Rgb {
    if i < OKABE_ITO.len() {
        OKABE_ITO[i]
    } else {
        colorous::TABLEAU10[(i - OKABE_ITO.len()) % colorous::TABLEAU10.len()].into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative luminance in `[0, 1]` (sRGB, Rec. 709 weights on linearised channels).
    fn luminance(c: Rgb) -> f64 {
        let lin = |c: u8| {
            let c = f64::from(c) / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c.0) + 0.7152 * lin(c.1) + 0.0722 * lin(c.2)
    }

    #[test]
    fn sequential_maps_get_lighter_and_diverging_maps_are_light_in_the_middle() {
        for map in [
            Colormap::Viridis,
            Colormap::Magma,
            Colormap::Inferno,
            Colormap::Cividis,
            Colormap::Greys,
        ] {
            assert!(
                luminance(map.at(1.0)) > luminance(map.at(0.0)) + 0.5,
                "{map:?}"
            );
        }
        for map in [Colormap::BlueRed, Colormap::PurpleOrange] {
            let mid = luminance(map.at(0.5));
            assert!(
                mid > 0.8 && mid > luminance(map.at(0.0)) && mid > luminance(map.at(1.0)),
                "{map:?}"
            );
        }
        let (lo, hi) = (Colormap::BlueRed.at(0.0), Colormap::BlueRed.at(1.0));
        assert!(lo.2 > lo.0 && hi.0 > hi.2, "negative blue, positive red");
    }

    #[test]
    fn missing_colour_is_no_level_of_its_map() {
        for map in [Colormap::Viridis, Colormap::Greys, Colormap::BlueRed] {
            let (missing, _) = map.missing();
            assert!(!map.levels().contains(&missing), "{map:?}");
        }
    }
}
