//! A fast path for well-formed episode records: a hand-written reader of the plain JSON that
//! CityNav's files (and the embedded dataset) hold, producing exactly the [`RawEpisode`] that
//! serde would. It gives up (`None`) on anything it does not read exactly as serde does — an
//! escape or control byte in a string, a number with an exponent or more than 15 digits, a
//! duplicate or unknown key, `null` where a list is expected, a value out of range, any syntax
//! error — and the caller then parses the record with serde, which also names the field of an
//! error. So every message stays serde's, and a record read here has the same values:
//!
//! - a number without a fraction is read as an integer and converted with `as f64`, as
//!   [`super::records::Coord`] does with serde's `visit_i64` / `visit_u64`;
//! - a number with a fraction and at most 15 digits in all is `m / 10^k` with both exactly
//!   representable (k ≤ 15): one IEEE division, correctly rounded, which is what serde_json's
//!   `float_roundtrip` parser returns.

use super::raw::{Block, RawEpisode};
use super::records::{Coords, Finite, First, FirstString};

/// Powers of ten exactly representable as f64.
const POW10: [f64; 16] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
];

struct Reader<'a> {
    b: &'a [u8],
    i: usize,
}

/// A number as serde would hand it to a visitor.
#[derive(Clone, Copy)]
enum Num {
    Int(i64),
    Float(f64),
}

impl Num {
    fn as_f64(self) -> f64 {
        match self {
            Num::Int(v) => v as f64,
            Num::Float(v) => v,
        }
    }
}

impl<'a> Reader<'a> {
    fn ws(&mut self) {
        while let Some(&c) = self.b.get(self.i) {
            if !matches!(c, b' ' | b'\t' | b'\n' | b'\r') {
                break;
            }
            self.i += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.b.get(self.i).copied()
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        (self.peek()? == c).then(|| self.i += 1)
    }

    /// A string without escapes or control bytes, and valid UTF-8.
    fn str(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let start = self.i;
        let rest = self.b.get(start..)?;
        let k = memchr::memchr2(b'"', b'\\', rest)?;
        let s = rest.get(..k)?;
        if rest.get(k) != Some(&b'"') || s.iter().any(|&c| c < 0x20) {
            return None;
        }
        self.i = start + k + 1;
        std::str::from_utf8(s).ok()
    }

    /// The digits from `i` on, appended to `m` (wrapping: callers refuse more than 15).
    #[inline]
    fn digits(&self, mut i: usize, mut m: u64) -> (usize, u64) {
        while let Some(&c) = self.b.get(i) {
            let d = c.wrapping_sub(b'0');
            if d > 9 {
                break;
            }
            m = m.wrapping_mul(10).wrapping_add(u64::from(d));
            i += 1;
        }
        (i, m)
    }

    fn num(&mut self) -> Option<Num> {
        self.ws();
        let neg = self.b.get(self.i) == Some(&b'-');
        if neg {
            self.i += 1;
        }
        let int_start = self.i;
        let (int_end, m) = self.digits(int_start, 0);
        let int_len = int_end - int_start;
        // JSON: at least one digit, and no leading zero before another digit.
        if int_len == 0 || int_len > 15 || (int_len > 1 && self.b.get(int_start) == Some(&b'0')) {
            return None;
        }
        let (end, m, frac) = if self.b.get(int_end) == Some(&b'.') {
            let (end, m) = self.digits(int_end + 1, m);
            let frac = end - int_end - 1;
            if frac == 0 || int_len + frac > 15 {
                return None;
            }
            (end, m, frac)
        } else {
            (int_end, m, 0)
        };
        self.i = end;
        // An exponent, or anything glued to the number, is left to serde.
        if let Some(&c) = self.b.get(end)
            && !matches!(c, b',' | b']' | b'}' | b' ' | b'\t' | b'\n' | b'\r')
        {
            return None;
        }
        if frac == 0 {
            // serde_json reads `-0` as the float -0.0, not as an integer.
            if neg && m == 0 {
                return Some(Num::Float(-0.0));
            }
            let v = i64::try_from(m).ok()?;
            return Some(Num::Int(if neg { -v } else { v }));
        }
        let v = m as f64 / *POW10.get(frac)?;
        Some(Num::Float(if neg { -v } else { v }))
    }

    fn int(&mut self) -> Option<i64> {
        match self.num()? {
            Num::Int(v) => Some(v),
            Num::Float(_) => None,
        }
    }

    /// A coordinate as [`super::records::Coord`] accepts it.
    fn coord(&mut self) -> Option<f64> {
        let v = self.num()?.as_f64();
        crate::model::coord_out_of_range(v).is_none().then_some(v)
    }

    /// `[a, b, …]`, each element read by `f`.
    fn list(&mut self, mut f: impl FnMut(&mut Self) -> Option<()>) -> Option<()> {
        self.eat(b'[')?;
        if self.peek()? == b']' {
            self.i += 1;
            return Some(());
        }
        loop {
            f(self)?;
            match self.peek()? {
                b',' => self.i += 1,
                b']' => {
                    self.i += 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    fn coords<const N: usize>(&mut self) -> Option<Coords<N>> {
        let mut out = Coords {
            len: 0,
            v: [0.0; N],
        };
        self.list(|r| {
            let c = r.coord()?;
            *out.v.get_mut(out.len)? = c;
            out.len += 1;
            Some(())
        })?;
        Some(out)
    }

    fn coords_list<const N: usize>(&mut self, capacity: usize) -> Option<Vec<Coords<N>>> {
        let mut v = Vec::with_capacity(capacity);
        self.list(|r| {
            v.push(r.coords::<N>()?);
            Some(())
        })?;
        Some(v)
    }

    fn first_int(&mut self) -> Option<First<i64>> {
        let mut first = None;
        self.list(|r| {
            let v = r.int()?;
            if first.is_none() {
                first = Some(v);
            }
            Some(())
        })?;
        Some(First(first))
    }

    fn finite(&mut self) -> Option<Finite> {
        Some(Finite(self.num()?.as_f64()))
    }

    /// CityNav's `block` as [`Block`] reads it.
    fn block(&mut self) -> Option<Block> {
        if self.peek()? == b'"' {
            let v = self.str()?;
            if v.trim() != v {
                return None;
            }
            let v = v.strip_prefix("block_").unwrap_or(v);
            return (!v.is_empty()).then(|| Block(v.to_string()));
        }
        Some(Block(self.int()?.to_string()))
    }
}

/// The record, when it is plain enough to read here; `None`: sanitize it and parse it with
/// serde. Read from the raw bytes: outside strings only ASCII JSON is accepted (a bare `NaN` or
/// `Infinity` is not a number here) and every string is checked to be UTF-8, so a record read
/// here is one [`crate::jsonscan::sanitize`] would have passed through unchanged.
pub(super) fn episode(bytes: &[u8]) -> Option<RawEpisode> {
    let mut r = Reader { b: bytes, i: 0 };
    let mut area = None;
    let mut block = None;
    let mut object_ids = None;
    let mut ann_ids = None;
    let mut descriptions: Option<Option<FirstString>> = None;
    let mut trajectory = None;
    let mut marker_positions = None;
    let mut target_positions = None;
    let mut total_score = None;
    let mut dist_marker_to_target = None;
    let mut split = None;
    let mut dist_start_to_target: Option<Option<Finite>> = None;
    r.eat(b'{')?;
    if r.peek()? != b'}' {
        loop {
            let key = r.str()?;
            r.eat(b':')?;
            // A key seen twice is serde's error ("duplicate field").
            fn set<T>(slot: &mut Option<T>, v: T) -> Option<()> {
                match slot {
                    Some(_) => None,
                    None => {
                        *slot = Some(v);
                        Some(())
                    }
                }
            }
            match key {
                "area" => set(&mut area, r.str()?.to_string())?,
                "block" => set(&mut block, r.block()?)?,
                "object_ids" => set(&mut object_ids, r.first_int()?)?,
                "ann_ids" => set(&mut ann_ids, r.first_int()?)?,
                "descriptions" => {
                    let mut first: Option<String> = None;
                    r.list(|r| {
                        let s = r.str()?;
                        if first.is_none() {
                            first = Some(s.to_string());
                        }
                        Some(())
                    })?;
                    set(&mut descriptions, Some(FirstString(first)))?;
                }
                "trajectory" => set(&mut trajectory, r.coords_list::<6>(32)?)?,
                "marker_positions" => set(&mut marker_positions, r.coords_list::<3>(1)?)?,
                "target_positions" => set(&mut target_positions, r.coords_list::<3>(1)?)?,
                "total_score" => set(&mut total_score, r.finite()?)?,
                "dist_marker_to_target" => set(&mut dist_marker_to_target, r.finite()?)?,
                "split" => set(&mut split, r.str()?.to_string())?,
                "dist_start_to_target" => {
                    r.ws();
                    let v = if r.b.get(r.i..).is_some_and(|s| s.starts_with(b"null")) {
                        r.i += 4;
                        None
                    } else {
                        Some(r.finite()?)
                    };
                    set(&mut dist_start_to_target, v)?;
                }
                _ => return None,
            }
            match r.peek()? {
                b',' => r.i += 1,
                b'}' => break,
                _ => return None,
            }
        }
    }
    r.eat(b'}')?;
    r.ws();
    if r.i != r.b.len() {
        return None;
    }
    Some(RawEpisode {
        area: area?,
        block: block?,
        object_ids: object_ids?,
        ann_ids: ann_ids?,
        descriptions: descriptions.flatten(),
        trajectory: trajectory?,
        marker_positions: marker_positions?,
        target_positions: target_positions?,
        total_score: total_score?,
        dist_marker_to_target: dist_marker_to_target?,
        split: split?,
        dist_start_to_target: dist_start_to_target.flatten(),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::source::FileSource;

    /// Everything the record holds, with numbers as bits (so -0.0 and 0.0 differ).
    fn key(r: &RawEpisode) -> String {
        let c = |v: &[Coords<6>]| -> Vec<(usize, Vec<u64>)> {
            v.iter()
                .map(|p| (p.len, p.v.iter().map(|x| x.to_bits()).collect()))
                .collect()
        };
        let c3 = |v: &[Coords<3>]| -> Vec<(usize, Vec<u64>)> {
            v.iter()
                .map(|p| (p.len, p.v.iter().map(|x| x.to_bits()).collect()))
                .collect()
        };
        format!(
            "{:?}",
            (
                &r.area,
                &r.block.0,
                r.object_ids.0,
                r.ann_ids.0,
                r.descriptions.as_ref().map(|d| d.0.clone()),
                c(&r.trajectory),
                c3(&r.marker_positions),
                c3(&r.target_positions),
                r.total_score.0.to_bits(),
                r.dist_marker_to_target.0.to_bits(),
                &r.split,
                r.dist_start_to_target.map(|d| d.0.to_bits()),
            )
        )
    }

    fn serde(text: &str) -> Option<RawEpisode> {
        super::super::records::parse_object_record::<RawEpisode>(text).ok()
    }

    /// The fast path reads a record as serde does, or leaves it to serde.
    fn check(text: &str) -> bool {
        let fast = episode(text.as_bytes());
        if let Some(f) = &fast {
            let s = serde(text)
                .unwrap_or_else(|| panic!("serde refuses what the fast path read: {text}"));
            assert_eq!(key(f), key(&s), "{text}");
        }
        fast.is_some()
    }

    fn record(num: &str) -> String {
        format!(
            r#"{{"area":"cambridge","block":"8","object_ids":[230, 1],"ann_ids":[0],"descriptions":["a b","c"],"trajectory":[[{num},1,2,3,4],[1.25,2,3,4,5,6]],"marker_positions":[[1,2,3]],"target_positions":[[1,2,3],[4,5,{num}]],"total_score":{num},"dist_marker_to_target":4.3336,"split":"test_unseen","dist_start_to_target":null}}"#
        )
    }

    #[test]
    fn numbers_read_as_serde_reads_them() {
        for n in [
            "0",
            "-0",
            "-0.0",
            "0.0",
            "1.5",
            "-782.85",
            "0.1",
            "0.3",
            "9999999",
            "-9999999.99999999",
            "1234567.89012345",
            "0.00000000000001",
        ] {
            assert!(check(&record(n)), "{n} should take the fast path");
        }
        for n in [
            "1234567890123456",
            "0.000000000000001",
            // Out of a coordinate's range: serde refuses it too.
            "123456789012345",
            "9007199254740.993",
            "1e5",
            "1E5",
            "1.5e-3",
            "00",
            "01.5",
            "1.",
            ".5",
            "-",
            "+1",
            "NaN",
            "null",
            "\"1\"",
            "1x",
        ] {
            assert!(!check(&record(n)), "{n} should be left to serde");
        }
    }

    #[test]
    fn anything_unusual_is_left_to_serde() {
        let base = record("1.5");
        assert!(check(&base));
        assert!(check(&format!("  {}\n", base)));
        assert!(check(&base.replace(",", " ,\n\t").replace(":", " : ")));
        for (from, to) in [
            (r#""block":"8""#, r#""block":8"#),
            (r#""block":"8""#, r#""block":"block_8""#),
            (r#""block":"8""#, r#""block":-3"#),
        ] {
            assert!(check(&base.replace(from, to)), "{to}");
        }
        for (from, to) in [
            (r#""area":"cambridge""#, r#""area":"cam\u0062ridge""#),
            (r#""area":"cambridge""#, r#""area":"cambridge","area":"x""#),
            (r#""area":"cambridge""#, r#""area":"cambridge","extra":1"#),
            (r#""area":"cambridge","#, ""),
            (r#""block":"8""#, r#""block":" 8""#),
            (r#""block":"8""#, r#""block":"block_""#),
            (r#""block":"8""#, r#""block":8.0"#),
            (r#""object_ids":[230, 1]"#, r#""object_ids":[230, 1.5]"#),
            (r#""descriptions":["a b","c"]"#, r#""descriptions":null"#),
            (r#""descriptions":["a b","c"]"#, r#""descriptions":["a",1]"#),
            ("[1,2,3]]", "[1,2,3,4,5,6,7]]"),
            ("[1,2,3]]", "[1,2,null]]"),
            ("[1,2,3]]", "[1,2,3]],"),
            ("[1,2,3]]", "[1,2,1e300]]"),
        ] {
            assert!(!check(&base.replace(from, to)), "{to}");
        }
        assert!(!check(&format!("{base}x")));
        // What sanitize would change or refuse is never read here.
        assert!(episode(base.replace("1.5", "NaN").as_bytes()).is_none());
        assert!(episode(base.replace("1.5", "-Infinity").as_bytes()).is_none());
        let mut bad = base.clone().into_bytes();
        let at = base.find("a b").expect("description");
        bad[at] = 0xFF;
        assert!(episode(&bad).is_none());
        assert!(!check("[1]"));
        assert!(!check(""));
    }

    #[test]
    fn every_embedded_record_reads_as_serde_reads_it() {
        let src = crate::synth::generate(&crate::synth::SynthConfig {
            seed: 3,
            scale: 0.2,
        })
        .expect("synth");
        let mut fast = 0;
        for split in crate::model::Split::ALL {
            let bytes = src
                .read(&crate::source::paths::split_file(split))
                .expect("reads")
                .expect("exists");
            for r in crate::jsonscan::split_array(&bytes).expect("scans") {
                let text = crate::jsonscan::sanitize(&bytes[r]).expect("utf-8");
                fast += usize::from(check(&text));
            }
        }
        assert!(fast > 1000, "{fast}");
    }
}
