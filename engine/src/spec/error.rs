//! Diagnostics for pipeline files: every error names the file, points at the line and column of
//! the offending key or value, and says what is allowed.

use std::sync::Arc;

use miette::{Diagnostic, NamedSource, SourceSpan};

use super::value::Span;

/// A pipeline file's name (as given on the command line) and text.
#[derive(Debug, Clone)]
pub struct Source {
    /// The file name as the user wrote it, or `<embedded quick pipeline>`.
    pub name: String,
    /// The whole text.
    pub text: Arc<String>,
}

impl Source {
    /// A source from a name and its text.
    pub fn new(name: impl Into<String>, text: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            text: Arc::new(text.into()),
        }
    }

    /// 1-based line and column of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let before = &self.text[..offset];
        let line = before.matches('\n').count() + 1;
        let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
        (line, col)
    }
}

/// An error in a pipeline file.
#[derive(Debug, thiserror::Error, Diagnostic)]
#[error("{message}")]
pub struct SpecError {
    message: String,
    #[source_code]
    src: NamedSource<Arc<String>>,
    #[label("{label}")]
    span: Option<SourceSpan>,
    label: String,
    #[help]
    help: Option<String>,
    location: Option<(usize, usize)>,
    file: String,
}

impl SpecError {
    /// An error at `span` of `source`.
    pub fn new(source: &Source, span: Option<Span>, message: impl Into<String>) -> Self {
        let location = span.as_ref().map(|s| source.line_col(s.start));
        Self {
            message: message.into(),
            src: NamedSource::new(source.name.clone(), source.text.clone()).with_language("TOML"),
            span: span.map(|s| SourceSpan::from(s.start..s.end.max(s.start))),
            label: "here".into(),
            help: None,
            location,
            file: source.name.clone(),
        }
    }

    /// Sets the label under the highlighted span.
    #[must_use]
    pub fn label(mut self, label: impl Into<String>) -> Self {
        self.label = label.into();
        self
    }

    /// Adds a hint: what is allowed, or what was probably meant.
    #[must_use]
    pub fn help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    /// The one-line message.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The hint, if any.
    pub fn help_text(&self) -> Option<&str> {
        self.help.as_deref()
    }

    /// The file name.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// 1-based line and column, where known.
    pub fn location(&self) -> Option<(usize, usize)> {
        self.location
    }

    /// `file:line:col: message` — a compact form for logs and JSON.
    pub fn short(&self) -> String {
        match self.location {
            Some((l, c)) => format!("{}:{l}:{c}: {}", self.file, self.message),
            None => format!("{}: {}", self.file, self.message),
        }
    }

    /// Renders the full diagnostic as plain text (no colours), as the CLI prints it.
    pub fn render(&self) -> String {
        render_plain(self)
    }
}

/// Renders any diagnostic as plain text with the source snippet, without colours.
pub fn render_plain(d: &dyn Diagnostic) -> String {
    let handler =
        miette::GraphicalReportHandler::new_themed(miette::GraphicalTheme::unicode_nocolor())
            .with_width(100)
            .with_links(false);
    let mut out = String::new();
    if handler.render_report(&mut out, d).is_err() {
        out = d.to_string();
    }
    out
}

/// "did you mean `x`?" for the closest allowed word, if it is close enough.
pub fn did_you_mean<'a>(word: &str, allowed: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    allowed
        .into_iter()
        .map(|a| (strsim::damerau_levenshtein(word, a), a))
        .filter(|(d, a)| *d <= 2.max(a.len() / 3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, a)| a)
}

/// A help text listing allowed words, with a suggestion first when one is close.
pub fn allowed_help(word: &str, allowed: &[&str]) -> String {
    let list = allowed
        .iter()
        .map(|a| format!("`{a}`"))
        .collect::<Vec<_>>()
        .join(", ");
    match did_you_mean(word, allowed.iter().copied()) {
        Some(s) => format!("did you mean `{s}`? allowed: {list}"),
        None => format!("allowed: {list}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_are_one_based() {
        let s = Source::new("p.toml", "a = 1\nbb = 2\n");
        assert_eq!(s.line_col(0), (1, 1));
        assert_eq!(s.line_col(6), (2, 1));
        assert_eq!(s.line_col(8), (2, 3));
    }

    #[test]
    fn suggestions_are_close_words_only() {
        assert_eq!(
            did_you_mean("simulat", ["simulate", "lift"]),
            Some("simulate")
        );
        assert_eq!(did_you_mean("zzzzzz", ["simulate", "lift"]), None);
    }
}
