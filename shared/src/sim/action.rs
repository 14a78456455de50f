//! The ten discrete actions of a flight (docs/model.md#actions): the simulator's input vocabulary.

/// Number of discrete actions.
pub const NUM_ACTIONS: usize = 10;

/// One of the ten actions (docs/model.md#actions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// 0: keep track and speed.
    Keep,
    /// 1: track := bearing to target.
    Direct,
    /// 2, 3, 4: turn right by 1, 2, 3 turn steps.
    Right(u8),
    /// 5, 6, 7: turn left by 1, 2, 3 turn steps.
    Left(u8),
    /// 8: speed up one speed step.
    Faster,
    /// 9: slow down one speed step.
    Slower,
}

impl Action {
    /// The action of index `a` (0..10).
    ///
    /// # Panics
    /// If `a >= NUM_ACTIONS`.
    #[inline]
    pub fn from_index(a: u8) -> Self {
        match a {
            0 => Action::Keep,
            1 => Action::Direct,
            2..=4 => Action::Right(a - 1),
            5..=7 => Action::Left(a - 4),
            8 => Action::Faster,
            9 => Action::Slower,
            _ => panic!("action index {a} out of range 0..{NUM_ACTIONS}"),
        }
    }

    /// The action's index (0..10).
    #[inline]
    pub fn index(self) -> u8 {
        match self {
            Action::Keep => 0,
            Action::Direct => 1,
            Action::Right(k) => k + 1,
            Action::Left(k) => k + 4,
            Action::Faster => 8,
            Action::Slower => 9,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_round_trip() {
        for a in 0..NUM_ACTIONS as u8 {
            assert_eq!(Action::from_index(a).index(), a);
        }
        assert_eq!(Action::from_index(4), Action::Right(3));
        assert_eq!(Action::from_index(5), Action::Left(1));
    }
}
