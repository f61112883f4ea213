//! The record kit shared by the loader's readers (`objects`, `episodes`) and the dataset
//! assembly in `loader/mod.rs`: the options and errors, the policy for a bad record, and the
//! parsing of one record with the field that failed. A module of its own, so that the readers
//! and `mod.rs`, which calls them, do not import each other.

use std::fmt;

use serde::de::{self, Deserializer, Visitor};

use crate::model::{RecordIssue, Split};

/// What to do with a malformed record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadRecordPolicy {
    /// Report it (in `issues` / `object_issues`) and go on.
    Skip,
    /// The first bad record, in file order, is an error.
    Refuse,
}

/// How to load a dataset.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Default [`BadRecordPolicy::Refuse`].
    pub on_bad_record: BadRecordPolicy,
    /// CityNav's marker filter: drop episodes whose `dist_marker_to_target > marker_filter_m`.
    /// Default on.
    pub marker_filter: bool,
    /// Default 30 m.
    pub marker_filter_m: f64,
    /// Take the instruction from `objects[map][obj].descriptions[desc_id]` instead of the
    /// record's `descriptions[0]`. Default off.
    pub legacy_instruction: bool,
    /// Splits to load; their files must exist. Default all four.
    pub splits: Vec<Split>,
    /// Splits whose files are read and hashed into [`crate::model::Dataset::data_hash`] but not
    /// parsed (a command that works on one split of a dataset keeps the hash of the whole
    /// dataset, as if it had loaded every split, without parsing or validating the others).
    /// Their files must exist. A split in both lists is loaded. Default none.
    pub hash_only: Vec<Split>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            on_bad_record: BadRecordPolicy::Refuse,
            marker_filter: true,
            marker_filter_m: 30.0,
            legacy_instruction: false,
            splits: Split::ALL.to_vec(),
            hash_only: Vec::new(),
        }
    }
}

/// Why a dataset could not be loaded. Every message is one line and ends with the file.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("required file is missing: {file}")]
    MissingFile { file: String },
    #[error("cannot read file ({error}): {file}")]
    Io { file: String, error: std::io::Error },
    /// The file cannot be split into records (not JSON of the expected shape, truncated, …).
    #[error("{error}: {file}")]
    Scan {
        file: String,
        error: crate::jsonscan::ScanError,
    },
    /// The first bad record under [`BadRecordPolicy::Refuse`].
    #[error("{0}")]
    BadRecord(Box<RecordIssue>),
}

impl LoadError {
    /// The record issue behind a [`LoadError::BadRecord`].
    pub fn issue(&self) -> Option<&RecordIssue> {
        match self {
            LoadError::BadRecord(i) => Some(i),
            _ => None,
        }
    }
}

/// One file read from the source.
pub(crate) struct FileData {
    pub rel: &'static str,
    /// How messages name it.
    pub display: String,
    pub bytes: Vec<u8>,
}

/// Applies the policy to one issue: keep it (Skip) or make it the error (Refuse).
pub(crate) fn report(
    policy: BadRecordPolicy,
    issues: &mut Vec<RecordIssue>,
    issue: RecordIssue,
) -> Result<(), LoadError> {
    match policy {
        BadRecordPolicy::Skip => {
            issues.push(issue);
            Ok(())
        }
        BadRecordPolicy::Refuse => Err(LoadError::BadRecord(Box::new(issue))),
    }
}

/// A record-level problem before the file name and index are attached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Problem {
    pub field: String,
    pub reason: String,
}

impl Problem {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Problem {
        Problem {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Parses one record that must be a JSON object (serde would also accept a struct written as an
/// array, with confusing messages).
pub(crate) fn parse_object_record<T: serde::de::DeserializeOwned>(
    text: &str,
) -> Result<T, Problem> {
    match text.trim_start().as_bytes().first() {
        Some(b'{') => parse_record(text),
        Some(&b) => Err(Problem::new(
            ".",
            format!(
                "expected a JSON object, found `{}`",
                char::from(b).escape_default()
            ),
        )),
        None => Err(Problem::new(".", "empty record")),
    }
}

/// Parses one record's text. The fast path is plain serde_json; only a failing record is
/// parsed again through `serde_path_to_error` to name the field.
pub(crate) fn parse_record<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, Problem> {
    match serde_json::from_str::<T>(text) {
        Ok(v) => Ok(v),
        Err(_) => {
            let mut de = serde_json::Deserializer::from_str(text);
            match serde_path_to_error::deserialize::<_, T>(&mut de) {
                Ok(v) => Ok(v),
                Err(e) => Err(problem_from_serde(&e)),
            }
        }
    }
}

fn problem_from_serde(e: &serde_path_to_error::Error<serde_json::Error>) -> Problem {
    let path = render_path(e.path());
    let msg = strip_location(&e.inner().to_string());
    if let Some(name) = msg
        .strip_prefix("missing field `")
        .and_then(|m| m.strip_suffix('`'))
    {
        let field = if path == "." {
            name.to_string()
        } else {
            format!("{path}.{name}")
        };
        return Problem::new(field, "missing field");
    }
    Problem::new(path, msg)
}

/// `trajectory[3][1]`, `a.b`; `.` for the record itself.
fn render_path(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut s = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => {
                s.push('[');
                s.push_str(&index.to_string());
                s.push(']');
            }
            Segment::Map { key } | Segment::Enum { variant: key } => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(key);
            }
            Segment::Unknown => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push('?');
            }
        }
    }
    if s.is_empty() {
        s.push('.');
    }
    s
}

/// serde_json appends ` at line L column C` (relative to the record, so misleading): drop it.
fn strip_location(msg: &str) -> String {
    const AT: &str = " at line ";
    if let Some((head, tail)) = msg.rsplit_once(AT) {
        let mut parts = tail.split(" column ");
        let digits = |p: Option<&str>| {
            p.is_some_and(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
        };
        if digits(parts.next()) && digits(parts.next()) && parts.next().is_none() {
            return head.to_string();
        }
    }
    msg.to_string()
}

pub(crate) const NOT_FINITE_COORD: &str = "coordinate is not a finite number";
pub(crate) const NOT_FINITE_NUMBER: &str = "value is not a finite number";

struct FiniteVisitor(&'static str);

impl<'de> Visitor<'de> for FiniteVisitor {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a finite number")
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(E::custom(self.0))
        }
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
        Ok(v as f64)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
        Ok(v as f64)
    }

    /// `null`, including a `NaN`/`Infinity` that [`crate::jsonscan::sanitize`] replaced.
    fn visit_unit<E: de::Error>(self) -> Result<f64, E> {
        Err(E::custom(self.0))
    }

    fn visit_none<E: de::Error>(self) -> Result<f64, E> {
        Err(E::custom(self.0))
    }
}

/// A coordinate: a finite number (`null`/`NaN`/`Infinity` → "coordinate is not a finite number").
#[derive(Debug, Clone, Copy)]
pub(crate) struct Coord(pub f64);

impl<'de> serde::Deserialize<'de> for Coord {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = d.deserialize_any(FiniteVisitor(NOT_FINITE_COORD))?;
        match crate::model::coord_out_of_range(v) {
            Some(why) => Err(de::Error::custom(why)),
            None => Ok(Coord(v)),
        }
    }
}

/// A scalar that must be a finite number (scores, distances).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Finite(pub f64);

impl<'de> serde::Deserialize<'de> for Finite {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(FiniteVisitor(NOT_FINITE_NUMBER))
            .map(Finite)
    }
}

/// A list of coordinates read without allocating: the first `N` values and how many there
/// were. Every value is read as a [`Coord`] (so a bad one names its index, as a `Vec<Coord>`
/// would), and anything but a list fails with serde's "expected a sequence", as a `Vec` does.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Coords<const N: usize> {
    pub len: usize,
    pub v: [f64; N],
}

impl<const N: usize> Coords<N> {
    /// The values, when there were at most `N`.
    pub fn get(&self) -> Option<&[f64]> {
        self.v.get(..self.len)
    }
}

impl<'de, const N: usize> serde::Deserialize<'de> for Coords<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = Coords<N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Coords<N>, A::Error> {
                let mut out = Coords {
                    len: 0,
                    v: [0.0; N],
                };
                while let Some(Coord(c)) = seq.next_element::<Coord>()? {
                    if let Some(slot) = out.v.get_mut(out.len) {
                        *slot = c;
                    }
                    out.len += 1;
                }
                Ok(out)
            }
        }
        d.deserialize_seq(V::<N>)
    }
}

/// `[x, y, z]` from [`Coords`], or the problem with it (as [`xyz`]).
pub(crate) fn xyz_of(v: &Coords<3>, field: impl FnOnce() -> String) -> Result<[f64; 3], Problem> {
    match v.get() {
        Some(&[x, y, z]) => Ok([x, y, z]),
        _ => Err(Problem::new(
            field(),
            format!("expected 3 numbers [x, y, z], got {}", v.len),
        )),
    }
}

/// A list whose first element is all that is kept; every element is still read as a `T` (so a
/// bad one names its index, as a `Vec<T>` would). `None` inside: the list was empty.
pub(crate) struct First<T>(pub Option<T>);

impl<'de, T: serde::Deserialize<'de>> serde::Deserialize<'de> for First<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: serde::Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = First<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<First<T>, A::Error> {
                let first = seq.next_element::<T>()?;
                while seq.next_element::<T>()?.is_some() {}
                Ok(First(first))
            }
        }
        d.deserialize_seq(V(std::marker::PhantomData))
    }
}

/// A list of strings whose first is kept; the others are checked to be strings (serde's
/// "expected a string", as for a `Vec<String>`) without being copied.
pub(crate) struct FirstString(pub Option<String>);

/// A string, read and dropped.
struct AnyStr;

impl<'de> serde::Deserialize<'de> for AnyStr {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = AnyStr;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a string")
            }
            fn visit_str<E: de::Error>(self, _: &str) -> Result<AnyStr, E> {
                Ok(AnyStr)
            }
            fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<AnyStr, E> {
                match std::str::from_utf8(v) {
                    Ok(_) => Ok(AnyStr),
                    Err(_) => Err(E::invalid_value(de::Unexpected::Bytes(v), &self)),
                }
            }
        }
        d.deserialize_string(V)
    }
}

impl<'de> serde::Deserialize<'de> for FirstString {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = FirstString;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a sequence")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<FirstString, A::Error> {
                let first = seq.next_element::<String>()?;
                if first.is_some() {
                    while seq.next_element::<AnyStr>()?.is_some() {}
                }
                Ok(FirstString(first))
            }
        }
        d.deserialize_seq(V)
    }
}

/// `[x, y, z]` from a list of coordinates, or the problem with it.
pub(crate) fn xyz(v: &[Coord], field: impl FnOnce() -> String) -> Result<[f64; 3], Problem> {
    match v {
        [x, y, z] => Ok([x.0, y.0, z.0]),
        _ => Err(Problem::new(
            field(),
            format!("expected 3 numbers [x, y, z], got {}", v.len()),
        )),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn location_suffix_is_stripped() {
        assert_eq!(
            strip_location("invalid type: null at line 1 column 23"),
            "invalid type: null"
        );
        assert_eq!(strip_location("x at line one"), "x at line one");
        assert_eq!(strip_location("plain"), "plain");
    }

    #[test]
    fn record_errors_name_the_field() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct R {
            a: Vec<Vec<Coord>>,
            b: Finite,
        }
        let p = parse_record::<R>(r#"{"a": [[1, 2], [3, null]], "b": 1}"#).unwrap_err();
        assert_eq!(p, Problem::new("a[1][1]", NOT_FINITE_COORD));
        let p = parse_record::<R>(r#"{"a": [[1, "2"]], "b": 1}"#).unwrap_err();
        assert_eq!(p.field, "a[0][1]");
        assert!(
            p.reason.starts_with("invalid type: string \"2\""),
            "{}",
            p.reason
        );
        let p = parse_record::<R>(r#"{"a": []}"#).unwrap_err();
        assert_eq!(p, Problem::new("b", "missing field"));
        let p = parse_record::<R>(r#"{"a": [], "b": null}"#).unwrap_err();
        assert_eq!(p, Problem::new("b", NOT_FINITE_NUMBER));
        let p = parse_object_record::<R>("[1]").unwrap_err();
        assert_eq!(p, Problem::new(".", "expected a JSON object, found `[`"));
        assert!(parse_record::<R>(r#"{"a": [[1e3, -2]], "b": 7}"#).is_ok());
    }
}
