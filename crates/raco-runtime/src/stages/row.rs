//! Feature rows built by name.
//!
//! [`feature_row!`] declares a row as a struct with one `f64` field per feature. The published
//! name list (`PRE_GATE`, `TERMINAL`, …) is the struct's `NAMES`, generated from the field
//! names in declaration order, and `push_to` writes the values in that same order. A stage fills
//! the row with a struct literal, so every feature gets exactly one value, by its name (a
//! missing, misspelt or repeated one does not compile), and a value cannot land in another
//! feature's column. Reordering the fields reorders the names and so changes the schema hash
//! ([`crate::bundle::schema_hash`] of `NAMES`), which the committed bundle then refuses and the
//! pinned hashes in `stages` tests catch.

/// A feature value as the models read it: non-finite → 0 (missing or invalid, as in the paper).
pub(crate) fn fin(x: f64) -> f32 {
    if x.is_finite() { x as f32 } else { 0.0 }
}

/// 1 for true, 0 for false.
pub(crate) fn flag(x: bool) -> f64 {
    if x { 1.0 } else { 0.0 }
}

/// Declares a feature row: `feature_row! { /// doc \n pub(crate) struct Row { a, b, c } }`.
macro_rules! feature_row {
    (
        $(#[$meta:meta])*
        $vis:vis struct $row:ident { $($(#[$fmeta:meta])* $field:ident),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        $vis struct $row {
            $($(#[$fmeta])* pub $field: f64,)+
        }

        impl $row {
            /// The feature names, in column order (the field order).
            pub const NAMES: &'static [&'static str] = &[$(stringify!($field)),+];

            /// Appends the values in the order of [`Self::NAMES`] (non-finite → 0).
            pub fn push_to(&self, out: &mut Vec<f32>) {
                $(out.push($crate::stages::row::fin(self.$field));)+
            }
        }
    };
}

pub(crate) use feature_row;

#[cfg(test)]
mod tests {
    feature_row! {
        struct Demo { first, second, third }
    }

    #[test]
    fn names_follow_the_fields_and_values_follow_the_names() {
        assert_eq!(Demo::NAMES, ["first", "second", "third"]);
        let mut out = Vec::new();
        Demo {
            third: 3.0,
            first: f64::NAN,
            second: 2.0,
        }
        .push_to(&mut out);
        assert_eq!(out, vec![0.0, 2.0, 3.0]);
    }
}
