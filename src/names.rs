//! Enums whose values have names: one table of names per enum, from which
//! `Display`, `FromStr`, serde and (with the `cli` feature) `clap::ValueEnum`
//! are derived, so the names are written once.

/// The error of parsing a named enum from text.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{given}` (expected {expected})")]
pub struct UnknownName {
    /// What was being parsed ("loss", "axis", …).
    pub what: &'static str,
    /// The text given.
    pub given: String,
    /// The accepted names, joined.
    pub expected: String,
}

/// Defines an enum whose variants have names: `ALL`, `name()`, `Display`,
/// `NAMES`, `FromStr` (with optional aliases), `Serialize`/`Deserialize` by name and,
/// with the `cli` feature, `clap::ValueEnum`.
///
/// ```
/// dockcal::named_enum! {
///     /// A colour.
///     pub enum Colour ("colour") {
///         /// Red.
///         Red = "red",
///         /// Green.
///         Green = "green" | "verde",
///     }
/// }
/// assert_eq!("verde".parse::<Colour>().unwrap(), Colour::Green);
/// assert_eq!(Colour::Red.to_string(), "red");
/// assert_eq!(Colour::NAMES, &["red", "green"]);
/// assert_eq!(serde_json::to_string(&Colour::Green).unwrap(), "\"green\"");
/// let e = "blue".parse::<Colour>().unwrap_err().to_string();
/// assert!(e.contains("unknown colour `blue`") && e.contains("red, green"), "{e}");
/// ```
#[macro_export]
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident ($what:literal) {
            $( $(#[$vmeta:meta])* $variant:ident = $text:literal $(| $alias:literal)* ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant ),+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// Every value's name, in declaration order (aliases aside).
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            /// The value's name, as written in files and on the command line.
            pub const fn name(&self) -> &'static str {
                match self { $($name::$variant => $text),+ }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::names::UnknownName;
            fn from_str(s: &str) -> ::std::result::Result<Self, Self::Err> {
                match s {
                    $( $text $(| $alias)* => Ok($name::$variant), )+
                    _ => Err($crate::names::UnknownName {
                        what: $what,
                        given: s.to_string(),
                        expected: [$($text),+].join(", "),
                    }),
                }
            }
        }

        impl ::serde::Serialize for $name {
            fn serialize<S: ::serde::Serializer>(&self, s: S) -> ::std::result::Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> ::serde::Deserialize<'de> for $name {
            fn deserialize<D: ::serde::Deserializer<'de>>(d: D) -> ::std::result::Result<Self, D::Error> {
                let s = <::std::borrow::Cow<'de, str> as ::serde::Deserialize>::deserialize(d)?;
                s.parse().map_err(<D::Error as ::serde::de::Error>::custom)
            }
        }

        $crate::__named_enum_clap!($name, $($variant = $text $(| $alias)*),+);
    };
}

#[cfg(feature = "cli")]
#[doc(hidden)]
#[macro_export]
macro_rules! __named_enum_clap {
    ($name:ident, $($variant:ident = $text:literal $(| $alias:literal)*),+) => {
        impl $crate::__clap::ValueEnum for $name {
            fn value_variants<'a>() -> &'a [Self] {
                $name::ALL
            }
            fn to_possible_value(&self) -> Option<$crate::__clap::builder::PossibleValue> {
                Some(match self {
                    $($name::$variant => $crate::__clap::builder::PossibleValue::new($text)$(.alias($alias))*),+
                })
            }
        }
    };
}

#[cfg(not(feature = "cli"))]
#[doc(hidden)]
#[macro_export]
macro_rules! __named_enum_clap {
    ($($t:tt)*) => {};
}

#[cfg(test)]
mod tests {
    crate::named_enum! {
        /// A test enum.
        pub enum Dir ("direction") {
            /// Up.
            Up = "up" | "u",
            /// Down.
            Down = "down",
        }
    }

    #[test]
    fn names_round_trip_through_every_form() {
        for d in Dir::ALL {
            assert_eq!(d.to_string().parse::<Dir>().unwrap(), *d);
            let j = serde_json::to_string(d).unwrap();
            assert_eq!(serde_json::from_str::<Dir>(&j).unwrap(), *d);
        }
        assert_eq!("u".parse::<Dir>().unwrap(), Dir::Up);
        assert_eq!(Dir::NAMES, ["up", "down"]);
        let e = serde_json::from_str::<Dir>("\"left\"")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown direction `left` (expected up, down)"),
            "{e}"
        );
    }
}

/// Per-axis values `[T; 3]` (yaw, roll, pitch) in JSON as `{"yaw": …, "roll": …,
/// "pitch": …}`, for `#[serde(with = "crate::names::axes")]`;
/// [`axes::option`] for an `Option<[T; 3]>`. Reading accepts the array form
/// `[yaw, roll, pitch]` too, as files of dockcal 0.1 before named axes wrote it
/// (accepted while such files are about; new files always name the axes).
///
/// ```
/// #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
/// struct S {
///     #[serde(with = "dockcal::names::axes")]
///     worst_arcsec: [f64; 3],
/// }
/// let s = S { worst_arcsec: [1.0, 2.0, 3.0] };
/// let text = serde_json::to_string(&s).unwrap();
/// assert_eq!(text, r#"{"worst_arcsec":{"yaw":1.0,"roll":2.0,"pitch":3.0}}"#);
/// assert_eq!(serde_json::from_str::<S>(&text).unwrap(), s);
/// assert_eq!(serde_json::from_str::<S>(r#"{"worst_arcsec":[1,2,3]}"#).unwrap(), s);
/// let e = serde_json::from_str::<S>(r#"{"worst_arcsec":{"yaw":1,"roll":2}}"#).unwrap_err();
/// assert!(e.to_string().contains("missing field `pitch`"), "{e}");
/// ```
pub mod axes {
    use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
    use serde::ser::{Serialize, SerializeStruct, Serializer};
    use std::fmt;
    use std::marker::PhantomData;

    /// The axes' names, in the order of the arrays.
    pub const NAMES: [&str; 3] = ["yaw", "roll", "pitch"];

    /// Per-axis values that (de)serialise with named axes.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Named<T>(pub [T; 3]);

    impl<T: Serialize> Serialize for Named<T> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut st = s.serialize_struct("Axes", 3)?;
            st.serialize_field("yaw", &self.0[0])?;
            st.serialize_field("roll", &self.0[1])?;
            st.serialize_field("pitch", &self.0[2])?;
            st.end()
        }
    }

    struct AxesVisitor<T>(PhantomData<T>);

    impl<'de, T: Deserialize<'de>> Visitor<'de> for AxesVisitor<T> {
        type Value = Named<T>;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("an object {\"yaw\": …, \"roll\": …, \"pitch\": …} (or the older array [yaw, roll, pitch])")
        }

        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut v: [Option<T>; 3] = [None, None, None];
            while let Some(k) = map.next_key::<String>()? {
                let Some(i) = NAMES.iter().position(|n| *n == k) else {
                    return Err(de::Error::unknown_field(&k, &NAMES));
                };
                if v[i].is_some() {
                    return Err(de::Error::duplicate_field(NAMES[i]));
                }
                v[i] = Some(map.next_value()?);
            }
            let [a, b, c] = v;
            let need = |x: Option<T>, i: usize| x.ok_or_else(|| de::Error::missing_field(NAMES[i]));
            Ok(Named([need(a, 0)?, need(b, 1)?, need(c, 2)?]))
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut next = |i: usize| -> Result<T, A::Error> {
                seq.next_element()?
                    .ok_or_else(|| de::Error::invalid_length(i, &"three values (yaw, roll, pitch)"))
            };
            let v = [next(0)?, next(1)?, next(2)?];
            if seq.next_element::<de::IgnoredAny>()?.is_some() {
                return Err(de::Error::invalid_length(
                    4,
                    &"three values (yaw, roll, pitch)",
                ));
            }
            Ok(Named(v))
        }
    }

    impl<'de, T: Deserialize<'de>> Deserialize<'de> for Named<T> {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            d.deserialize_any(AxesVisitor(PhantomData))
        }
    }

    /// Writes `[yaw, roll, pitch]` as an object of named axes.
    pub fn serialize<S: Serializer, T: Serialize + Copy>(
        v: &[T; 3],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        Named(*v).serialize(s)
    }

    /// Reads an object of named axes, or the older array.
    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
        d: D,
    ) -> Result<[T; 3], D::Error> {
        Named::deserialize(d).map(|n| n.0)
    }

    /// [`axes`](self) for an `Option<[T; 3]>` (`null` or absent is `None`; add
    /// `#[serde(default)]` for absent).
    pub mod option {
        use super::Named;
        use serde::{Deserialize, Deserializer, Serialize, Serializer};

        /// Writes `Some` as an object of named axes, `None` as `null`.
        pub fn serialize<S: Serializer, T: Serialize + Copy>(
            v: &Option<[T; 3]>,
            s: S,
        ) -> Result<S::Ok, S::Error> {
            v.map(Named).serialize(s)
        }

        /// Reads `null`, an object of named axes, or the older array.
        pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
            d: D,
        ) -> Result<Option<[T; 3]>, D::Error> {
            Ok(Option::<Named<T>>::deserialize(d)?.map(|n| n.0))
        }
    }
}
