//! Run names: the one part of every service and node name a user chooses, checked once
//! here so that every name built from one is valid for iceoryx2.

use std::fmt;
use std::str::FromStr;

/// Longest accepted run name.
pub const MAX_RUN_NAME_LEN: usize = 64;

/// Why a run name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunNameError {
    /// The name is empty.
    #[error("run name is empty")]
    Empty,
    /// The name is longer than [`MAX_RUN_NAME_LEN`].
    #[error("run name `{name}` is {len} characters long, at most {MAX_RUN_NAME_LEN} are allowed")]
    TooLong {
        /// The refused name.
        name: String,
        /// Its length in bytes.
        len: usize,
    },
    /// The name holds a character outside `[A-Za-z0-9_-]`.
    #[error(
        "run name `{name}` has {ch:?} at position {position}; only A-Z, a-z, 0-9, `_` and `-` are allowed"
    )]
    BadChar {
        /// The refused name.
        name: String,
        /// The first bad character.
        ch: char,
        /// Its character index.
        position: usize,
    },
}

/// A validated run name: 1 to 64 characters from `[A-Za-z0-9_-]`.
///
/// The character set keeps `/` (the separator of service names) and anything a shell or
/// file system would treat specially out of names, so runs can never alias each other.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunName(String);

impl RunName {
    /// Validates `name`.
    pub fn new(name: &str) -> Result<Self, RunNameError> {
        if name.is_empty() {
            return Err(RunNameError::Empty);
        }
        if let Some((position, ch)) = name
            .chars()
            .enumerate()
            .find(|(_, c)| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
        {
            return Err(RunNameError::BadChar {
                name: name.to_owned(),
                ch,
                position,
            });
        }
        if name.len() > MAX_RUN_NAME_LEN {
            return Err(RunNameError::TooLong {
                name: name.to_owned(),
                len: name.len(),
            });
        }
        Ok(Self(name.to_owned()))
    }

    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for RunName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for RunName {
    type Err = RunNameError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

impl TryFrom<&str> for RunName {
    type Error = RunNameError;
    fn try_from(s: &str) -> Result<Self, Self::Error> {
        Self::new(s)
    }
}
