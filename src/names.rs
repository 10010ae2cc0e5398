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
