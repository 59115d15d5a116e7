//! [`TrackConfig`] by field name through its serde form: every field as text ([`TrackConfig::fields`]) and
//! fields overridden from text or TOML values ([`TrackConfig::set`], [`TrackConfig::from_toml`]). The field and
//! choice names come from the derives alone.

use std::borrow::Cow;
use std::fmt::Display;
use std::sync::OnceLock;

use serde::de::value::{MapDeserializer, StrDeserializer};
use serde::de::{self, IntoDeserializer, Visitor};
use serde::ser::{self, Impossible, Serialize};
use serde::{Deserialize, forward_to_deserialize_any};

use super::config::TrackConfig;
use crate::{Error, Result};

/// One field's new value: the text of a flag or a value of a TOML file.
#[derive(Clone, Copy, Debug)]
pub(super) enum Input<'a> {
    /// Text, as `--set field=value` gives it: numbers in Rust's syntax, choices by name.
    Text(&'a str),
    /// A TOML value: an integer, a float or a string (read as [`Input::Text`]).
    Toml(&'a toml::Value),
}

impl TrackConfig {
    /// Sets the field `field` (one of the names [`TrackConfig::fields`] gives) from its text form; enumerations
    /// take their names in snake case (`feature_gradient`, `seam_aware`, …), in any case. The result is checked
    /// with [`TrackConfig::validate`].
    pub fn set(&mut self, field: &str, value: &str) -> Result<()> {
        *self = self.with([(field, Input::Text(value))])?;
        Ok(())
    }

    /// Every field as `(name, value)` text pairs, in declaration order; [`TrackConfig::set`] reads them back.
    #[must_use]
    pub fn fields(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        // Every field is a number or a unit variant, which `ValueText` writes, so this cannot fail.
        let _ = self.serialize(Fields(&mut out));
        out
    }

    /// This configuration with `overrides` applied, checked with [`TrackConfig::validate`]: the current fields as
    /// text, each overridden one replaced, all read back through the derived `Deserialize`.
    pub(super) fn with<'a>(&self, overrides: impl IntoIterator<Item = (&'a str, Input<'a>)>) -> Result<Self> {
        let current = self.fields();
        let mut entries: Vec<(&str, Input<'_>)> = current
            .iter()
            .map(|(field, text)| (*field, Input::Text(text)))
            .collect();
        for (field, input) in overrides {
            match entries.iter_mut().find(|(name, _)| *name == field) {
                Some(entry) => entry.1 = input,
                None => entries.push((field, input)),
            }
        }
        let settings = entries
            .into_iter()
            .map(|(field, input)| (field, Setting { field, input }));
        let out = Self::deserialize(MapDeserializer::new(settings)).map_err(|SetError(e)| e)?;
        out.validate()?;
        Ok(out)
    }
}

/// The error of the serde passes, a crate [`Error`] naming the field.
#[derive(Debug)]
struct SetError(Error);

impl Display for SetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for SetError {}

impl de::Error for SetError {
    fn custom<T: Display>(msg: T) -> Self {
        Self(Error::InvalidConfig {
            field: "(configuration)".to_owned(),
            value: String::new(),
            expected: msg.to_string().into(),
        })
    }

    fn unknown_field(field: &str, expected: &'static [&'static str]) -> Self {
        // Only `TrackConfig` is read with this error, so there is one list of fields.
        static FIELDS: OnceLock<String> = OnceLock::new();
        Self(Error::UnknownName {
            what: "configuration field",
            name: field.to_owned(),
            expected: FIELDS.get_or_init(|| expected.join(", ")),
        })
    }
}

impl ser::Error for SetError {
    fn custom<T: Display>(msg: T) -> Self {
        <Self as de::Error>::custom(msg)
    }
}

/// `names` as a list in prose: `a or b`, `a, b or c`.
fn one_of(names: &[&str]) -> String {
    match names.split_last() {
        Some((last, [])) => (*last).to_owned(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

/// One field's value as the derived `Deserialize` reads it: counts, reals and choices.
struct Setting<'a> {
    field: &'a str,
    input: Input<'a>,
}

impl<'a> Setting<'a> {
    /// The text of a flag or of a TOML string, trimmed.
    fn text(&self) -> Option<&'a str> {
        match self.input {
            Input::Text(text) => Some(text.trim()),
            Input::Toml(toml::Value::String(text)) => Some(text.trim()),
            Input::Toml(_) => None,
        }
    }

    fn invalid(&self, expected: impl Into<Cow<'static, str>>) -> SetError {
        let value = match self.input {
            Input::Text(text) => text.to_owned(),
            Input::Toml(toml::Value::String(text)) => text.clone(),
            Input::Toml(toml::Value::Integer(i)) => i.to_string(),
            Input::Toml(toml::Value::Float(f)) => f.to_string(),
            Input::Toml(toml::Value::Boolean(b)) => b.to_string(),
            Input::Toml(other) => format!("{other:?}"),
        };
        SetError(Error::InvalidConfig {
            field: self.field.to_owned(),
            value,
            expected: expected.into(),
        })
    }
}

impl<'de> IntoDeserializer<'de, SetError> for Setting<'_> {
    type Deserializer = Self;

    fn into_deserializer(self) -> Self {
        self
    }
}

impl<'de> de::Deserializer<'de> for Setting<'_> {
    type Error = SetError;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> std::result::Result<V::Value, SetError> {
        Err(self.invalid("a number or a name"))
    }

    fn deserialize_u64<V: Visitor<'de>>(self, visitor: V) -> std::result::Result<V::Value, SetError> {
        /// 2⁶⁴: whole floats below it are counts.
        const COUNT_LIMIT: f64 = 18_446_744_073_709_551_616.0;
        let count = match self.input {
            Input::Toml(&toml::Value::Integer(i)) => u64::try_from(i).ok(),
            Input::Toml(&toml::Value::Float(f))
                if f.is_sign_positive() && f.fract() == 0.0 && f < COUNT_LIMIT =>
            {
                Some(f as u64)
            }
            _ => self.text().and_then(|text| text.parse().ok()),
        };
        match count {
            Some(count) => visitor.visit_u64(count),
            None => Err(self.invalid("a non-negative integer")),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> std::result::Result<V::Value, SetError> {
        let real = match self.input {
            Input::Toml(&toml::Value::Integer(i)) => Some(i as f64),
            Input::Toml(&toml::Value::Float(f)) => Some(f),
            _ => self.text().and_then(|text| text.parse().ok()),
        };
        match real {
            Some(real) => visitor.visit_f64(real),
            None => Err(self.invalid("a number")),
        }
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _: &'static str,
        variants: &'static [&'static str],
        visitor: V,
    ) -> std::result::Result<V::Value, SetError> {
        let chosen = self
            .text()
            .and_then(|text| variants.iter().find(|name| name.eq_ignore_ascii_case(text)));
        match chosen {
            Some(name) => visitor.visit_enum(StrDeserializer::<SetError>::new(name)),
            None => Err(self.invalid(one_of(variants))),
        }
    }

    forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u128 f32 char str string bytes byte_buf option unit unit_struct
        newtype_struct seq tuple tuple_struct map struct identifier ignored_any
    }
}

/// Serializes a struct into its `(field, text)` pairs.
struct Fields<'a>(&'a mut Vec<(&'static str, String)>);

/// Serializes a number or a unit variant into its text.
struct ValueText;

type Res<T> = std::result::Result<T, SetError>;

fn unsupported<T>() -> Res<T> {
    Err(<SetError as de::Error>::custom(
        "a value other than a number or a name",
    ))
}

/// The methods of a [`ser::Serializer`] whose values a configuration does not hold.
macro_rules! unsupported {
    ($($method:ident($($arg:ty),*);)*) => {
        $(fn $method(self, $(_: $arg),*) -> Res<Self::Ok> {
            unsupported()
        })*
    };
}

/// The rest of a [`ser::Serializer`]: compound values and the scalars a configuration does not hold.
macro_rules! unsupported_serializer {
    ($($method:ident($($arg:ty),*);)*) => {
        type Error = SetError;
        type SerializeSeq = Impossible<Self::Ok, SetError>;
        type SerializeTuple = Impossible<Self::Ok, SetError>;
        type SerializeTupleStruct = Impossible<Self::Ok, SetError>;
        type SerializeTupleVariant = Impossible<Self::Ok, SetError>;
        type SerializeMap = Impossible<Self::Ok, SetError>;
        type SerializeStructVariant = Impossible<Self::Ok, SetError>;

        unsupported! {
            serialize_bool(bool);
            serialize_i8(i8);
            serialize_i16(i16);
            serialize_i32(i32);
            serialize_i64(i64);
            serialize_u8(u8);
            serialize_u16(u16);
            serialize_u32(u32);
            serialize_f32(f32);
            serialize_char(char);
            serialize_str(&str);
            serialize_bytes(&[u8]);
            serialize_none();
            serialize_unit();
            serialize_unit_struct(&'static str);
            $($method($($arg),*);)*
        }

        fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Res<Self::Ok> {
            unsupported()
        }
        fn serialize_newtype_struct<T: ?Sized + Serialize>(self, _: &'static str, _: &T) -> Res<Self::Ok> {
            unsupported()
        }
        fn serialize_newtype_variant<T: ?Sized + Serialize>(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: &T,
        ) -> Res<Self::Ok> {
            unsupported()
        }
        fn serialize_seq(self, _: Option<usize>) -> Res<Self::SerializeSeq> {
            unsupported()
        }
        fn serialize_tuple(self, _: usize) -> Res<Self::SerializeTuple> {
            unsupported()
        }
        fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Res<Self::SerializeTupleStruct> {
            unsupported()
        }
        fn serialize_tuple_variant(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Res<Self::SerializeTupleVariant> {
            unsupported()
        }
        fn serialize_map(self, _: Option<usize>) -> Res<Self::SerializeMap> {
            unsupported()
        }
        fn serialize_struct_variant(
            self,
            _: &'static str,
            _: u32,
            _: &'static str,
            _: usize,
        ) -> Res<Self::SerializeStructVariant> {
            unsupported()
        }
    };
}

impl ser::Serializer for Fields<'_> {
    type Ok = ();
    type SerializeStruct = Self;

    unsupported_serializer! {
        serialize_u64(u64);
        serialize_f64(f64);
        serialize_unit_variant(&'static str, u32, &'static str);
    }

    fn serialize_struct(self, _: &'static str, _: usize) -> Res<Self> {
        Ok(self)
    }
}

impl ser::SerializeStruct for Fields<'_> {
    type Ok = ();
    type Error = SetError;

    fn serialize_field<T: ?Sized + Serialize>(&mut self, key: &'static str, value: &T) -> Res<()> {
        self.0.push((key, value.serialize(ValueText)?));
        Ok(())
    }

    fn end(self) -> Res<()> {
        Ok(())
    }
}

impl ser::Serializer for ValueText {
    type Ok = String;
    type SerializeStruct = Impossible<String, SetError>;

    unsupported_serializer! {}

    fn serialize_struct(self, _: &'static str, _: usize) -> Res<Self::SerializeStruct> {
        unsupported()
    }

    fn serialize_u64(self, v: u64) -> Res<String> {
        Ok(v.to_string())
    }

    fn serialize_f64(self, v: f64) -> Res<String> {
        Ok(v.to_string())
    }

    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> Res<String> {
        Ok(variant.to_owned())
    }
}
