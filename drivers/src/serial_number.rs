//! The block serial number, validated once and used everywhere (CLI, protocol, storage, HTTP).
//!
//! A serial number is 1–64 characters of `A–Z`, `a–z`, `0–9`, `-`, `_` and `.`, the first
//! of them a letter or a digit (so `.`, `..`, `.hidden` and `-flag` are not serials: each
//! would be a path segment or a command-line flag, not a block). The spelling is kept as the
//! block reports it; the station treats serials that differ only in ASCII case as the same
//! device.

use std::fmt;

/// A validated block serial number.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SerialNumber(String);

/// Why a text is not a serial number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SerialNumberError {
    /// Empty text.
    #[error("serial number is empty (expected 1-64 characters of A-Z a-z 0-9 - _ .)")]
    Empty,
    /// More than 64 characters.
    #[error("serial number is {0} characters long (at most 64)")]
    TooLong(usize),
    /// A character outside the allowed set.
    #[error("serial number contains {found:?} at position {position} (allowed: A-Z a-z 0-9 - _ .)")]
    BadCharacter {
        /// The offending character.
        found: char,
        /// Its 0-based character position.
        position: usize,
    },
    /// The first character is not a letter or a digit.
    #[error("serial number starts with {0:?} (it must start with A-Z a-z or 0-9)")]
    BadStart(char),
}

impl SerialNumber {
    /// Longest allowed serial number, in characters (all allowed characters are one byte).
    pub const MAX_LEN: usize = 64;

    /// Validates `text` as a serial number.
    pub fn parse(text: &str) -> Result<Self, SerialNumberError> {
        if text.is_empty() {
            return Err(SerialNumberError::Empty);
        }
        for (position, found) in text.chars().enumerate() {
            if !(found.is_ascii_alphanumeric() || matches!(found, '-' | '_' | '.')) {
                return Err(SerialNumberError::BadCharacter { found, position });
            }
        }
        if text.len() > Self::MAX_LEN {
            return Err(SerialNumberError::TooLong(text.len()));
        }
        match text.chars().next() {
            Some(first) if !first.is_ascii_alphanumeric() => {
                Err(SerialNumberError::BadStart(first))
            }
            _ => Ok(Self(text.to_owned())),
        }
    }

    /// The serial number as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for SerialNumber {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for SerialNumber {
    type Err = SerialNumberError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl serde::Serialize for SerialNumber {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.0)
    }
}

impl<'de> serde::Deserialize<'de> for SerialNumber {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        Self::parse(&text).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_the_allowed_alphabet() {
        assert!(SerialNumber::parse("SB-2026_001.a").is_ok());
        assert!(SerialNumber::parse(&"x".repeat(64)).is_ok());
    }

    #[test]
    fn rejects_empty_long_and_foreign_characters() {
        assert_eq!(SerialNumber::parse(""), Err(SerialNumberError::Empty));
        assert_eq!(
            SerialNumber::parse(&"x".repeat(65)),
            Err(SerialNumberError::TooLong(65))
        );
        assert_eq!(
            SerialNumber::parse("ab/c"),
            Err(SerialNumberError::BadCharacter {
                found: '/',
                position: 2
            })
        );
        assert!(SerialNumber::parse("é").is_err());
        assert!(SerialNumber::parse("a b").is_err());
    }

    #[test]
    fn rejects_path_segments_and_flags() {
        for (text, first) in [
            (".", '.'),
            ("..", '.'),
            (".hidden", '.'),
            ("-rf", '-'),
            ("_x", '_'),
        ] {
            assert_eq!(
                SerialNumber::parse(text),
                Err(SerialNumberError::BadStart(first)),
                "{text:?}"
            );
        }
        assert!(SerialNumber::parse("a..b").is_ok());
        assert!(SerialNumber::parse("0.").is_ok());
    }
}
