//! The error of parsing one of the runtime's closed name sets ([`crate::runner::Variant`],
//! [`crate::stages::terminal::TerminalMode`], [`crate::models::ModelName`]): it says which
//! name was given and lists every valid one, so a command line or a Python call can show it as
//! it is.

/// A name outside its closed set, with the valid names in their canonical order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{given}` ({})", valid.join(", "))]
pub struct UnknownName {
    /// What kind of name it is ("variant", "terminal mode", "model").
    pub what: &'static str,
    pub given: String,
    pub valid: Vec<&'static str>,
}

/// Finds `s` among `all` by `name`, or says which names are valid.
pub(crate) fn parse_name<T: Copy>(
    what: &'static str,
    s: &str,
    all: &[T],
    name: impl Fn(T) -> &'static str,
) -> Result<T, UnknownName> {
    all.iter()
        .copied()
        .find(|&x| name(x) == s)
        .ok_or_else(|| UnknownName {
            what,
            given: s.to_string(),
            valid: all.iter().map(|&x| name(x)).collect(),
        })
}
