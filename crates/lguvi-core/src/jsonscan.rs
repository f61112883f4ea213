//! A byte-level JSON scanner, so that one bad record never kills a whole file.
//!
//! Real public copies of CityNav contain invalid UTF-8 bytes and the bare `NaN` / `Infinity`
//! tokens Python's `json` module writes; either makes `serde_json` reject the entire file. This
//! module finds record boundaries without decoding anything:
//!
//! - [`split_array`]: byte ranges of a top-level array's elements;
//! - [`split_object`]: (key, value range) of a top-level object's entries, in file order;
//! - [`sanitize`]: one record's bytes as `&str`, bare `NaN`/`Infinity`/`-Infinity` replaced by
//!   `null`, or the JSON path of the string holding an invalid UTF-8 byte.
//!
//! The scanner only tracks strings (with escapes) and bracket nesting, iteratively (no recursion,
//! so deeply nested input cannot overflow the stack). Scalars and the inner syntax of each
//! element are left to `serde_json`, which then parses each record on its own.

use std::borrow::Cow;
use std::fmt;
use std::ops::Range;

/// What went wrong while splitting a file into records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanErrorKind {
    /// Nothing but whitespace.
    Empty,
    /// The first value is not `[`.
    NotAnArray { found: u8 },
    /// The first value is not `{`.
    NotAnObject { found: u8 },
    /// End of input inside a value.
    Truncated,
    /// A value was expected (e.g. after `,` or `:`).
    ExpectedValue { found: u8 },
    /// An object key (a string) was expected.
    ExpectedKey { found: u8 },
    /// `:` was expected after an object key.
    ExpectedColon { found: u8 },
    /// `,` or the closing bracket was expected after an element.
    ExpectedCommaOrEnd { close: u8, found: u8 },
    /// A closing bracket that does not match the open one.
    MismatchedBracket { found: u8 },
    /// Something after the closing bracket of the top-level value.
    TrailingGarbage { found: u8 },
}

/// Shows a byte as `x` when printable ASCII, else as `0xNN`.
struct ShowByte(u8);

impl fmt::Display for ShowByte {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_ascii_graphic() {
            write!(f, "`{}`", self.0 as char)
        } else {
            write!(f, "byte 0x{:02X}", self.0)
        }
    }
}

impl fmt::Display for ScanErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ScanErrorKind::Empty => f.write_str("file is empty"),
            ScanErrorKind::NotAnArray { found } => {
                write!(f, "expected a JSON array (`[`), found {}", ShowByte(found))
            }
            ScanErrorKind::NotAnObject { found } => {
                write!(
                    f,
                    "expected a JSON object (`{{`), found {}",
                    ShowByte(found)
                )
            }
            ScanErrorKind::Truncated => f.write_str("file is truncated"),
            ScanErrorKind::ExpectedValue { found } => {
                write!(f, "expected a value, found {}", ShowByte(found))
            }
            ScanErrorKind::ExpectedKey { found } => {
                write!(f, "expected an object key, found {}", ShowByte(found))
            }
            ScanErrorKind::ExpectedColon { found } => {
                write!(f, "expected `:` after the key, found {}", ShowByte(found))
            }
            ScanErrorKind::ExpectedCommaOrEnd { close, found } => write!(
                f,
                "expected `,` or `{}` after the element, found {}",
                close as char,
                ShowByte(found)
            ),
            ScanErrorKind::MismatchedBracket { found } => {
                write!(f, "mismatched closing bracket {}", ShowByte(found))
            }
            ScanErrorKind::TrailingGarbage { found } => {
                write!(
                    f,
                    "unexpected {} after the end of the value",
                    ShowByte(found)
                )
            }
        }
    }
}

/// A file that cannot be split into records. `offset` is a byte offset into the scanned input;
/// `element` the index of the element (array) or entry (object) being read, where known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanError {
    pub offset: usize,
    pub element: Option<usize>,
    pub kind: ScanErrorKind,
}

impl ScanError {
    /// The same error for input that is a sub-slice starting at `base` of a larger buffer.
    pub fn shifted(mut self, base: usize) -> ScanError {
        self.offset += base;
        self
    }
}

impl fmt::Display for ScanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.kind)?;
        if let Some(e) = self.element {
            write!(f, " (element {e})")?;
        }
        write!(f, " at byte {}", self.offset)
    }
}

impl std::error::Error for ScanError {}

/// Invalid UTF-8 in a record. `offset` is relative to the value given to [`sanitize`]; `field`
/// the JSON path of the string holding the bad byte (e.g. `descriptions[0]`; `.` for the root).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadBytes {
    pub offset: usize,
    pub field: String,
}

impl fmt::Display for BadBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "invalid UTF-8 at byte {} in `{}`",
            self.offset, self.field
        )
    }
}

impl std::error::Error for BadBytes {}

#[inline]
fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r')
}

/// Bytes that end a bare scalar token.
#[inline]
fn is_delim(b: u8) -> bool {
    is_ws(b) || matches!(b, b',' | b']' | b'}' | b'[' | b'{' | b'"' | b':')
}

#[inline]
fn skip_ws(bytes: &[u8], mut i: usize) -> usize {
    while let Some(&b) = bytes.get(i) {
        if !is_ws(b) {
            break;
        }
        i += 1;
    }
    i
}

/// Skips a leading UTF-8 byte-order mark and whitespace.
fn skip_bom_ws(bytes: &[u8]) -> usize {
    let start = if bytes.starts_with(&[0xEF, 0xBB, 0xBF]) {
        3
    } else {
        0
    };
    skip_ws(bytes, start)
}

/// `start` is at an opening `"`; returns the index just past the closing `"`, or `None` when
/// the input ends inside the string.
#[inline]
fn skip_string(bytes: &[u8], start: usize) -> Option<usize> {
    let mut i = start + 1;
    loop {
        let rest = bytes.get(i..)?;
        let k = memchr::memchr2(b'"', b'\\', rest)?;
        i += k;
        if bytes.get(i) == Some(&b'\\') {
            // The escaped byte can never close the string; `\uXXXX` digits are plain bytes.
            i += 2;
        } else {
            return Some(i + 1);
        }
    }
}

type KindAt = (usize, ScanErrorKind);

/// The bytes [`skip_value`] stops at inside a container: `"`, `[`, `]`, `{` and `}` (a table,
/// one load per byte, instead of five comparisons).
static STRUCTURAL: [bool; 256] = {
    let mut t = [false; 256];
    t[b'"' as usize] = true;
    t[b'[' as usize] = true;
    t[b']' as usize] = true;
    t[b'{' as usize] = true;
    t[b'}' as usize] = true;
    t
};

/// `start` is at the first byte of a value; returns the index just past it.
fn skip_value(bytes: &[u8], start: usize) -> Result<usize, KindAt> {
    let Some(&first) = bytes.get(start) else {
        return Err((bytes.len(), ScanErrorKind::Truncated));
    };
    match first {
        b'"' => skip_string(bytes, start).ok_or((bytes.len(), ScanErrorKind::Truncated)),
        b'[' | b'{' => {
            let mut stack: Vec<u8> = Vec::with_capacity(8);
            stack.push(first);
            let mut i = start + 1;
            loop {
                let rest = bytes.get(i..).unwrap_or_default();
                let Some(k) = rest.iter().position(|&b| STRUCTURAL[usize::from(b)]) else {
                    return Err((bytes.len(), ScanErrorKind::Truncated));
                };
                i += k;
                let b = rest.get(k).copied().unwrap_or(0);
                match b {
                    b'"' => {
                        i = skip_string(bytes, i).ok_or((bytes.len(), ScanErrorKind::Truncated))?;
                        continue;
                    }
                    b'[' | b'{' => stack.push(b),
                    _ => {
                        let open = if b == b']' { b'[' } else { b'{' };
                        if stack.pop() != Some(open) {
                            return Err((i, ScanErrorKind::MismatchedBracket { found: b }));
                        }
                        if stack.is_empty() {
                            return Ok(i + 1);
                        }
                    }
                }
                i += 1;
            }
        }
        b']' | b'}' | b',' | b':' => Err((start, ScanErrorKind::ExpectedValue { found: first })),
        _ => {
            let mut i = start;
            while let Some(&b) = bytes.get(i) {
                if is_delim(b) {
                    break;
                }
                i += 1;
            }
            Ok(i)
        }
    }
}

fn err(offset: usize, element: Option<usize>, kind: ScanErrorKind) -> ScanError {
    ScanError {
        offset,
        element,
        kind,
    }
}

fn finish(bytes: &[u8], after_close: usize) -> Result<(), ScanError> {
    let i = skip_ws(bytes, after_close);
    match bytes.get(i) {
        None => Ok(()),
        Some(&found) => Err(err(i, None, ScanErrorKind::TrailingGarbage { found })),
    }
}

/// The byte ranges of the elements of the top-level array in `bytes`, in order.
///
/// Each range covers exactly one element (no surrounding whitespace or commas). Element
/// contents are not validated beyond strings and bracket nesting.
pub fn split_array(bytes: &[u8]) -> Result<Vec<Range<usize>>, ScanError> {
    let mut i = skip_bom_ws(bytes);
    match bytes.get(i) {
        None => return Err(err(i, None, ScanErrorKind::Empty)),
        Some(b'[') => {}
        Some(&found) => return Err(err(i, None, ScanErrorKind::NotAnArray { found })),
    }
    let mut out: Vec<Range<usize>> = Vec::new();
    i = skip_ws(bytes, i + 1);
    if bytes.get(i) == Some(&b']') {
        finish(bytes, i + 1)?;
        return Ok(out);
    }
    loop {
        let element = Some(out.len());
        i = skip_ws(bytes, i);
        let end = skip_value(bytes, i).map_err(|(o, k)| err(o, element, k))?;
        out.push(i..end);
        i = skip_ws(bytes, end);
        match bytes.get(i) {
            None => return Err(err(i, element, ScanErrorKind::Truncated)),
            Some(b',') => i += 1,
            Some(b']') => {
                finish(bytes, i + 1)?;
                return Ok(out);
            }
            Some(&found) => {
                return Err(err(
                    i,
                    element,
                    ScanErrorKind::ExpectedCommaOrEnd { close: b']', found },
                ));
            }
        }
    }
}

/// The entries of the top-level object in `bytes`: each key (unescaped; invalid UTF-8 decoded
/// lossily) and the byte range of its value, in file order. Duplicate keys are all returned.
pub fn split_object(bytes: &[u8]) -> Result<Vec<(String, Range<usize>)>, ScanError> {
    let mut i = skip_bom_ws(bytes);
    match bytes.get(i) {
        None => return Err(err(i, None, ScanErrorKind::Empty)),
        Some(b'{') => {}
        Some(&found) => return Err(err(i, None, ScanErrorKind::NotAnObject { found })),
    }
    let mut out: Vec<(String, Range<usize>)> = Vec::new();
    i = skip_ws(bytes, i + 1);
    if bytes.get(i) == Some(&b'}') {
        finish(bytes, i + 1)?;
        return Ok(out);
    }
    loop {
        let element = Some(out.len());
        i = skip_ws(bytes, i);
        match bytes.get(i) {
            None => return Err(err(i, element, ScanErrorKind::Truncated)),
            Some(b'"') => {}
            Some(&found) => return Err(err(i, element, ScanErrorKind::ExpectedKey { found })),
        }
        let key_end = skip_string(bytes, i)
            .ok_or_else(|| err(bytes.len(), element, ScanErrorKind::Truncated))?;
        let key = unescape_lossy(bytes.get(i + 1..key_end - 1).unwrap_or_default());
        i = skip_ws(bytes, key_end);
        match bytes.get(i) {
            None => return Err(err(i, element, ScanErrorKind::Truncated)),
            Some(b':') => {}
            Some(&found) => return Err(err(i, element, ScanErrorKind::ExpectedColon { found })),
        }
        i = skip_ws(bytes, i + 1);
        let end = skip_value(bytes, i).map_err(|(o, k)| err(o, element, k))?;
        out.push((key, i..end));
        i = skip_ws(bytes, end);
        match bytes.get(i) {
            None => return Err(err(i, element, ScanErrorKind::Truncated)),
            Some(b',') => i += 1,
            Some(b'}') => {
                finish(bytes, i + 1)?;
                return Ok(out);
            }
            Some(&found) => {
                return Err(err(
                    i,
                    element,
                    ScanErrorKind::ExpectedCommaOrEnd { close: b'}', found },
                ));
            }
        }
    }
}

fn hex4(bytes: &[u8]) -> Option<u32> {
    let s = std::str::from_utf8(bytes.get(..4)?).ok()?;
    if !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

fn push_char(out: &mut Vec<u8>, c: char) {
    let mut buf = [0u8; 4];
    out.extend_from_slice(c.encode_utf8(&mut buf).as_bytes());
}

/// Decodes the inside of a JSON string (no quotes). Bad escapes and lone surrogates become
/// U+FFFD; invalid UTF-8 is decoded lossily.
fn unescape_lossy(raw: &[u8]) -> String {
    if !raw.contains(&b'\\') {
        return String::from_utf8_lossy(raw).into_owned();
    }
    let mut out: Vec<u8> = Vec::with_capacity(raw.len());
    let mut i = 0;
    while let Some(&b) = raw.get(i) {
        if b != b'\\' {
            out.push(b);
            i += 1;
            continue;
        }
        let Some(&e) = raw.get(i + 1) else {
            push_char(&mut out, char::REPLACEMENT_CHARACTER);
            break;
        };
        i += 2;
        let simple = match e {
            b'"' => Some(b'"'),
            b'\\' => Some(b'\\'),
            b'/' => Some(b'/'),
            b'b' => Some(0x08),
            b'f' => Some(0x0C),
            b'n' => Some(b'\n'),
            b'r' => Some(b'\r'),
            b't' => Some(b'\t'),
            _ => None,
        };
        if let Some(s) = simple {
            out.push(s);
            continue;
        }
        if e != b'u' {
            push_char(&mut out, char::REPLACEMENT_CHARACTER);
            continue;
        }
        let Some(hi) = raw.get(i..).and_then(hex4) else {
            push_char(&mut out, char::REPLACEMENT_CHARACTER);
            continue;
        };
        i += 4;
        let code = if (0xD800..0xDC00).contains(&hi) {
            // A high surrogate must be followed by `\u` + a low surrogate.
            let lo = if raw.get(i..i + 2) == Some(b"\\u") {
                raw.get(i + 2..)
                    .and_then(hex4)
                    .filter(|lo| (0xDC00..0xE000).contains(lo))
            } else {
                None
            };
            match lo {
                Some(lo) => {
                    i += 6;
                    0x10000 + ((hi - 0xD800) << 10) + (lo - 0xDC00)
                }
                None => 0xFFFD,
            }
        } else {
            hi
        };
        push_char(
            &mut out,
            char::from_u32(code).unwrap_or(char::REPLACEMENT_CHARACTER),
        );
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// If a bare non-finite token (`NaN`, `Infinity`, `-Infinity`) starts at `i`, its length.
#[inline]
fn bare_token_len(bytes: &[u8], i: usize) -> Option<usize> {
    let rest = bytes.get(i..)?;
    let len = if rest.starts_with(b"NaN") {
        3
    } else if rest.starts_with(b"Infinity") {
        8
    } else if rest.starts_with(b"-Infinity") {
        9
    } else {
        return None;
    };
    let before_ok = i == 0 || bytes.get(i - 1).is_some_and(|&b| is_delim(b));
    let after_ok = bytes.get(i + len).is_none_or(|&b| is_delim(b));
    (before_ok && after_ok).then_some(len)
}

/// `value` as `&str`, with bare `NaN`, `Infinity` and `-Infinity` tokens (outside strings)
/// replaced by `null`; borrowed unless a replacement was made. Invalid UTF-8 anywhere gives
/// [`BadBytes`] naming the JSON path of the string (or value) that holds the first bad byte.
pub fn sanitize(value: &[u8]) -> Result<Cow<'_, str>, BadBytes> {
    let text = match std::str::from_utf8(value) {
        Ok(t) => t,
        Err(e) => {
            let offset = e.valid_up_to();
            return Err(BadBytes {
                offset,
                field: path_at(value, offset),
            });
        }
    };
    let bytes = text.as_bytes();
    let mut out: Option<String> = None;
    let mut copied = 0;
    let mut i = 0;
    // Only a string, `NaN` or `Infinity` (`-Infinity` is found by its `I`) matters: jump from one
    // such byte to the next.
    while let Some(k) = bytes
        .get(i..)
        .and_then(|rest| memchr::memchr3(b'"', b'N', b'I', rest))
    {
        i += k;
        if bytes.get(i) == Some(&b'"') {
            i = skip_string(bytes, i).unwrap_or(bytes.len());
            continue;
        }
        // A `-` right before the `I` starts the token; `Infinity` after a `-` that does not
        // make `-Infinity` is not a token either (a `-` is no delimiter).
        let start = if i > 0 && bytes.get(i - 1) == Some(&b'-') {
            i - 1
        } else {
            i
        };
        match bare_token_len(bytes, start) {
            Some(len) => {
                let s = out.get_or_insert_with(|| String::with_capacity(text.len() + 16));
                // `copied` and `start` sit on ASCII bytes, so these are char boundaries.
                s.push_str(text.get(copied..start).unwrap_or_default());
                s.push_str("null");
                i = start + len;
                copied = i;
            }
            None => i += 1,
        }
    }
    Ok(match out {
        None => Cow::Borrowed(text),
        Some(mut s) => {
            s.push_str(text.get(copied..).unwrap_or_default());
            Cow::Owned(s)
        }
    })
}

/// One open container while tracking the JSON path.
enum Frame {
    Array {
        index: usize,
    },
    Object {
        key: Option<String>,
        expect_key: bool,
    },
}

fn render_path(stack: &[Frame], extra_key: Option<&str>) -> String {
    let mut s = String::new();
    for frame in stack {
        match frame {
            Frame::Array { index } => {
                s.push('[');
                s.push_str(&index.to_string());
                s.push(']');
            }
            Frame::Object { key: Some(k), .. } => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Frame::Object { key: None, .. } => {}
        }
    }
    if let Some(k) = extra_key {
        if !s.is_empty() {
            s.push('.');
        }
        s.push_str(k);
    }
    if s.is_empty() {
        s.push('.');
    }
    s
}

/// The JSON path of the string or scalar that contains byte `offset` of `value`. Only called
/// on the error path, so it may allocate freely.
fn path_at(value: &[u8], offset: usize) -> String {
    let mut stack: Vec<Frame> = Vec::new();
    let mut i = 0;
    while let Some(&b) = value.get(i) {
        if i >= offset {
            // `offset` is outside any string: a bare scalar (or garbage) at this point.
            return render_path(&stack, None);
        }
        match b {
            b'"' => {
                let end = skip_string(value, i).unwrap_or(value.len());
                let is_key = matches!(
                    stack.last(),
                    Some(Frame::Object {
                        expect_key: true,
                        ..
                    })
                );
                let inner = value
                    .get(i + 1..end.saturating_sub(1).max(i + 1))
                    .unwrap_or_default();
                if offset < end {
                    let key = is_key.then(|| unescape_lossy(inner));
                    return render_path(&stack, key.as_deref());
                }
                if is_key && let Some(Frame::Object { key, expect_key }) = stack.last_mut() {
                    *key = Some(unescape_lossy(inner));
                    *expect_key = false;
                }
                i = end;
                continue;
            }
            b'[' => stack.push(Frame::Array { index: 0 }),
            b'{' => stack.push(Frame::Object {
                key: None,
                expect_key: true,
            }),
            b']' | b'}' => {
                stack.pop();
            }
            b',' => match stack.last_mut() {
                Some(Frame::Array { index }) => *index += 1,
                Some(Frame::Object { key, expect_key }) => {
                    *key = None;
                    *expect_key = true;
                }
                None => {}
            },
            _ => {}
        }
        i += 1;
    }
    render_path(&stack, None)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    fn elems<'a>(bytes: &'a [u8], ranges: &[Range<usize>]) -> Vec<&'a [u8]> {
        ranges.iter().map(|r| &bytes[r.clone()]).collect()
    }

    #[test]
    fn array_of_mixed_values() {
        let src = br#" [ {"a": [1, {"b": "x]}"}]}, "s\"t\\", 12.5e3 , [], {}, null,
            [[["deep"]]], "\u00e9\"]" ] "#;
        let r = split_array(src).unwrap();
        assert_eq!(
            elems(src, &r),
            vec![
                &br#"{"a": [1, {"b": "x]}"}]}"#[..],
                br#""s\"t\\""#,
                b"12.5e3",
                b"[]",
                b"{}",
                b"null",
                br#"[[["deep"]]]"#,
                br#""\u00e9\"]""#,
            ]
        );
    }

    #[test]
    fn empty_arrays() {
        assert_eq!(split_array(b"[]").unwrap(), vec![]);
        assert_eq!(split_array(b"  [ \n ]  \n").unwrap(), vec![]);
        assert_eq!(split_array(b"\xEF\xBB\xBF[1]").unwrap(), vec![4..5]);
    }

    #[test]
    fn array_with_bad_utf8_and_nan_still_splits() {
        let src = b"[{\"d\": \"caf\xFF\"}, {\"t\": [NaN, -Infinity]}]";
        let r = split_array(src).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(&src[r[1].clone()], b"{\"t\": [NaN, -Infinity]}");
    }

    #[test]
    fn array_errors() {
        let e = split_array(b"").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::Empty);
        let e = split_array(b"  {\"a\": 1}").unwrap_err();
        assert_eq!(
            (e.offset, e.kind),
            (2, ScanErrorKind::NotAnArray { found: b'{' })
        );
        // Truncated inside the third element.
        let e = split_array(b"[1, 2, {\"a\": [1, 2").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::Truncated);
        assert_eq!(e.element, Some(2));
        assert_eq!(e.offset, 18);
        // Truncated inside a string.
        let e = split_array(b"[\"abc").unwrap_err();
        assert_eq!((e.kind, e.element), (ScanErrorKind::Truncated, Some(0)));
        // Truncated after an element.
        let e = split_array(b"[1, 2").unwrap_err();
        assert_eq!((e.kind, e.element), (ScanErrorKind::Truncated, Some(1)));
        // Garbage between elements.
        let e = split_array(b"[{\"a\":1} x, 2]").unwrap_err();
        assert_eq!(
            (e.offset, e.element, e.kind),
            (
                9,
                Some(0),
                ScanErrorKind::ExpectedCommaOrEnd {
                    close: b']',
                    found: b'x'
                }
            )
        );
        // Missing value after a comma.
        let e = split_array(b"[1,,2]").unwrap_err();
        assert_eq!(
            (e.offset, e.element, e.kind),
            (3, Some(1), ScanErrorKind::ExpectedValue { found: b',' })
        );
        let e = split_array(b"[1,]").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::ExpectedValue { found: b']' });
        // Trailing garbage.
        let e = split_array(b"[1, 2] ]").unwrap_err();
        assert_eq!((e.offset, e.element), (7, None));
        assert_eq!(e.kind, ScanErrorKind::TrailingGarbage { found: b']' });
        // Mismatched brackets inside an element.
        let e = split_array(b"[[1, 2}]").unwrap_err();
        assert_eq!(
            (e.offset, e.element, e.kind),
            (6, Some(0), ScanErrorKind::MismatchedBracket { found: b'}' })
        );
        assert_eq!(
            e.to_string(),
            "mismatched closing bracket `}` (element 0) at byte 6"
        );
    }

    #[test]
    fn deep_nesting_does_not_recurse() {
        let mut src = b"[".to_vec();
        src.extend(std::iter::repeat_n(b'[', 200_000));
        src.extend(std::iter::repeat_n(b']', 200_000));
        src.push(b']');
        let r = split_array(&src).unwrap();
        assert_eq!(r, vec![1..400_001]);
    }

    #[test]
    fn object_entries_in_order() {
        let src = br#"{ "b": {"x": "}"}, "a\"k": [1, 2], "\u00e9\ud83d\ude00": "v", "b": 3 }"#;
        let e = split_object(src).unwrap();
        let keys: Vec<&str> = e.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, vec!["b", "a\"k", "\u{e9}\u{1F600}", "b"]);
        assert_eq!(&src[e[0].1.clone()], br#"{"x": "}"}"#);
        assert_eq!(&src[e[1].1.clone()], b"[1, 2]");
        assert_eq!(&src[e[3].1.clone()], b"3");
        assert_eq!(split_object(b" {} ").unwrap(), vec![]);
    }

    #[test]
    fn object_keys_with_bad_bytes_are_lossy() {
        let src = b"{\"caf\xFF\": 1, \"ok\": 2}";
        let e = split_object(src).unwrap();
        assert_eq!(e[0].0, "caf\u{FFFD}");
        assert_eq!(e[1].0, "ok");
        assert_eq!(unescape_lossy(br"\ud83d x"), "\u{FFFD} x");
        assert_eq!(unescape_lossy(br"\q\u12"), "\u{FFFD}\u{FFFD}12");
    }

    #[test]
    fn object_errors() {
        let e = split_object(b"[1]").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::NotAnObject { found: b'[' });
        let e = split_object(b"{\"a\": 1, 2: 3}").unwrap_err();
        assert_eq!(
            (e.offset, e.element, e.kind),
            (9, Some(1), ScanErrorKind::ExpectedKey { found: b'2' })
        );
        let e = split_object(b"{\"a\" 1}").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::ExpectedColon { found: b'1' });
        let e = split_object(b"{\"a\": {\"b\": 1}").unwrap_err();
        assert_eq!((e.kind, e.element), (ScanErrorKind::Truncated, Some(0)));
        let e = split_object(b"{\"a\": 1} x").unwrap_err();
        assert_eq!(e.kind, ScanErrorKind::TrailingGarbage { found: b'x' });
        let e = split_object(b"{\"a\": 1 \"b\": 2}").unwrap_err();
        assert_eq!(
            e.kind,
            ScanErrorKind::ExpectedCommaOrEnd {
                close: b'}',
                found: b'"'
            }
        );
        assert_eq!(e.shifted(100).offset, 108);
    }

    #[test]
    fn sanitize_borrows_clean_input() {
        let v = br#"{"a": [1.5, -2, 1e10], "s": "NaN Infinity -Infinity"}"#;
        let s = sanitize(v).unwrap();
        assert!(matches!(s, Cow::Borrowed(_)));
        assert_eq!(s.as_bytes(), v);
    }

    #[test]
    fn sanitize_replaces_bare_non_finite_tokens() {
        let v = br#"{"t": [NaN, Infinity,-Infinity], "n":NaN, "s": "x \"NaN\" \\", "z": [1,NaN]}"#;
        let s = sanitize(v).unwrap();
        assert!(matches!(s, Cow::Owned(_)));
        assert_eq!(
            s,
            r#"{"t": [null, null,null], "n":null, "s": "x \"NaN\" \\", "z": [1,null]}"#
        );
        // A top-level bare token.
        assert_eq!(sanitize(b"NaN").unwrap(), "null");
        // Not a bare token: left for serde to reject.
        assert_eq!(
            sanitize(b"[NaNa, xNaN, -Inf]").unwrap(),
            "[NaNa, xNaN, -Inf]"
        );
        let parsed: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert!(parsed["t"][0].is_null());
        assert_eq!(parsed["s"], "x \"NaN\" \\");
    }

    #[test]
    fn sanitize_names_the_field_of_bad_bytes() {
        let v = b"{\"id\": 3, \"descriptions\": [\"ok\", \"caf\xFF\"], \"x\": 1}";
        let e = sanitize(v).unwrap_err();
        assert_eq!(e.field, "descriptions[1]");
        assert_eq!(v[e.offset], 0xFF);

        let v = b"{\"a\": {\"b\": [{\"c\": \"\\\"x\\\\\"}, {\"d\": [0, \"\xC3\"]}]}}";
        let e = sanitize(v).unwrap_err();
        assert_eq!(e.field, "a.b[1].d[1]");

        // In a key.
        let v = b"{\"ok\": 1, \"k\xFF\": 2}";
        let e = sanitize(v).unwrap_err();
        assert_eq!(e.field, "k\u{FFFD}");

        // Outside any string, and at the root.
        let e = sanitize(b"[1, 2, \xFF]").unwrap_err();
        assert_eq!((e.offset, e.field.as_str()), (7, "[2]"));
        let e = sanitize(b"\"\xFF\"").unwrap_err();
        assert_eq!(e.field, ".");
        assert_eq!(e.to_string(), "invalid UTF-8 at byte 1 in `.`");
    }

    fn json_value() -> impl proptest::strategy::Strategy<Value = serde_json::Value> {
        use proptest::prelude::*;
        use serde_json::Value;
        let leaf = prop_oneof![
            Just(Value::Null),
            any::<bool>().prop_map(Value::Bool),
            any::<i64>().prop_map(Value::from),
            (-1e9f64..1e9).prop_map(Value::from),
            "[\"\\\\ a-z\\[\\]{}:,\u{e9}\u{1F600}\n\t]{0,12}".prop_map(Value::String),
        ];
        leaf.prop_recursive(4, 48, 6, |inner| {
            prop_oneof![
                proptest::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
                proptest::collection::btree_map("[\"a-z\\\\{]{0,6}", inner, 0..6)
                    .prop_map(|m| Value::Object(m.into_iter().collect())),
            ]
        })
    }

    proptest::proptest! {
        /// Splitting what serde_json wrote gives back exactly its elements and entries.
        #[test]
        fn split_matches_serde(
            items in proptest::collection::vec(json_value(), 0..8),
            pretty in proptest::bool::ANY,
        ) {
            let arr = serde_json::Value::Array(items.clone());
            let text = if pretty {
                serde_json::to_string_pretty(&arr).unwrap()
            } else {
                serde_json::to_string(&arr).unwrap()
            };
            let ranges = split_array(text.as_bytes()).unwrap();
            proptest::prop_assert_eq!(ranges.len(), items.len());
            for (r, want) in ranges.iter().zip(&items) {
                let got: serde_json::Value = serde_json::from_str(&text[r.clone()]).unwrap();
                proptest::prop_assert_eq!(&got, want);
                proptest::prop_assert!(matches!(sanitize(text[r.clone()].as_bytes()), Ok(Cow::Borrowed(_))));
            }
            let obj: serde_json::Map<String, serde_json::Value> =
                items.iter().enumerate().map(|(i, v)| (format!("k\"{i}\\"), v.clone())).collect();
            let text = serde_json::to_string(&obj).unwrap();
            let entries = split_object(text.as_bytes()).unwrap();
            proptest::prop_assert_eq!(entries.len(), obj.len());
            for ((k, r), (wk, wv)) in entries.iter().zip(&obj) {
                proptest::prop_assert_eq!(k, wk);
                let got: serde_json::Value = serde_json::from_str(&text[r.clone()]).unwrap();
                proptest::prop_assert_eq!(&got, wv);
            }
        }

        /// Arbitrary bytes never panic the scanner.
        #[test]
        fn arbitrary_bytes_never_panic(
            bytes in proptest::collection::vec(
                proptest::prop_oneof![
                    proptest::num::u8::ANY,
                    proptest::sample::select(b"[]{}\",:\\ aNI-nfy\xff\xc3u0".to_vec()),
                ],
                0..64,
            ),
        ) {
            let _ = split_array(&bytes);
            let _ = split_object(&bytes);
            let _ = sanitize(&bytes);
            let mut wrapped = b"[".to_vec();
            wrapped.extend_from_slice(&bytes);
            let _ = split_array(&wrapped);
        }
    }
}
