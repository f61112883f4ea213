//! sha256 as lowercase hex, the one hash helper of the workspace: of one byte string, of
//! several (length-prefixed, so the split between them counts), and streaming
//! ([`Sha256Hex`], for files read in pieces: `source::sha256_input`, the dataset hash; or
//! finished as its 32 bytes, for a key that is never shown: the runtime's model-output memo).

use sha2::{Digest, Sha256};

/// Lowercase hex of any bytes.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// sha256 of `bytes`, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// sha256 (hex) of the given byte strings, each prefixed with its length (u64, little
/// endian), so that `["ab", "c"]` and `["a", "bc"]` differ.
pub fn sha256_hex_parts(parts: &[&[u8]]) -> String {
    let mut h = Sha256Hex::new();
    for p in parts {
        h.update(&(p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finish()
}

/// A sha256 fed in pieces, finished as hex.
#[derive(Debug, Clone, Default)]
pub struct Sha256Hex(Sha256);

impl Sha256Hex {
    pub fn new() -> Sha256Hex {
        Sha256Hex(Sha256::new())
    }

    pub fn update(&mut self, bytes: &[u8]) {
        self.0.update(bytes);
    }

    pub fn finish(self) -> String {
        hex(&self.0.finalize())
    }

    /// The digest's 32 bytes (what [`Sha256Hex::finish`] writes as hex).
    pub fn finish_bytes(self) -> [u8; 32] {
        self.0.finalize().into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_digests_and_length_prefixed_parts() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let mut h = Sha256Hex::new();
        h.update(b"a");
        h.update(b"bc");
        let bytes = h.clone().finish_bytes();
        assert_eq!(h.finish(), sha256_hex(b"abc"));
        assert_eq!(hex(&bytes), sha256_hex(b"abc"));
        assert_ne!(
            sha256_hex_parts(&[b"ab", b"c"]),
            sha256_hex_parts(&[b"a", b"bc"])
        );
        assert_eq!(hex(&[0, 15, 255]), "000fff");
    }
}
