//! Training, validation and test splits without leakage. Frames of one recording are near
//! duplicates of their neighbours, so a split never interleaves them: several sequences
//! are split by sequence (each whole sequence in one split, drawn with a seed), and one
//! sequence by contiguous blocks of frames (train first, then validation, then test), with
//! a gap of frames between blocks that belongs to no split.

use std::fmt;
use std::str::FromStr;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// One split of a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training.
    Train,
    /// Validation.
    Val,
    /// Test.
    Test,
}

impl Split {
    /// Every split, in order.
    pub const ALL: [Self; 3] = [Self::Train, Self::Val, Self::Test];

    /// Its name in files and folders: `train`, `val`, `test`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Val => "val",
            Self::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "train" => Ok(Self::Train),
            "val" | "valid" | "validation" => Ok(Self::Val),
            "test" => Ok(Self::Test),
            other => Err(format!("unknown split {other:?} (train, val or test)")),
        }
    }
}

/// The fractions of a dataset that go to validation and test; the rest trains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SplitFractions {
    /// Validation fraction, 0–1.
    pub val: f64,
    /// Test fraction, 0–1.
    pub test: f64,
}

impl SplitFractions {
    /// A merged dataset's default: 15% validation, 10% test.
    pub const DATASET_DEFAULT: Self = Self {
        val: 0.15,
        test: 0.10,
    };

    /// One sequence's export: 15% validation, no test.
    pub const SEQUENCE_EXPORT: Self = Self {
        val: 0.15,
        test: 0.0,
    };
}

impl FromStr for SplitFractions {
    type Err = String;

    /// Parses `val=0.15,test=0.1` (either may be left out, meaning 0).
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let mut fractions = Self {
            val: 0.0,
            test: 0.0,
        };
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (name, value) = part
                .split_once('=')
                .ok_or_else(|| format!("expected `name=fraction`, found {part:?}"))?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("{part:?}: the fraction is not a number"))?;
            if !(0.0..1.0).contains(&value) {
                return Err(format!(
                    "{part:?}: a fraction must be at least 0 and below 1"
                ));
            }
            match name.trim().parse::<Split>()? {
                Split::Val => fractions.val = value,
                Split::Test => fractions.test = value,
                Split::Train => {
                    return Err("give the val and test fractions; train is the rest".to_owned());
                }
            }
        }
        if fractions.val + fractions.test >= 1.0 {
            return Err(format!(
                "val {} and test {} leave nothing to train on",
                fractions.val, fractions.test
            ));
        }
        Ok(fractions)
    }
}

/// Frames left out between two blocks of one sequence, so that the frames on either side
/// are not near duplicates: 2% of the frames, at least 1 and at most 30 (a second at
/// 30 Hz).
#[must_use]
pub fn default_gap_frames(frames: usize) -> usize {
    (frames / 50).clamp(1, 30)
}

/// Contiguous blocks of one sequence's frames: `[0, train_end)` trains, then `gap`
/// frames of no split, `[val_start, val_end)` validates, another gap, and
/// `[test_start, frames)` tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct FrameBlocks {
    /// Frames in all (positions among the frames labelled, not frame numbers).
    pub frames: usize,
    /// End of the training block.
    pub train_end: usize,
    /// Start of the validation block.
    pub val_start: usize,
    /// End of the validation block.
    pub val_end: usize,
    /// Start of the test block.
    pub test_start: usize,
}

impl FrameBlocks {
    /// Blocks of `frames` frames with about `fractions` of them validating and testing
    /// (each block that is asked for gets at least one frame when the frames allow it,
    /// and training always keeps at least one), `gap` frames between blocks.
    #[must_use]
    pub fn new(frames: usize, fractions: SplitFractions, gap: usize) -> Self {
        let share = |f: f64| {
            if f > 0.0 {
                ((f * frames as f64).round() as usize).max(1)
            } else {
                0
            }
        };
        let (mut val, mut test) = (share(fractions.val), share(fractions.test));
        let needed = |val: usize, test: usize| {
            1 + val + test + gap * (usize::from(val > 0) + usize::from(test > 0))
        };
        // Too few frames: the test block goes first, then the validation block.
        while test > 0 && needed(val, test) > frames {
            test -= 1;
        }
        while val > 0 && needed(val, test) > frames {
            val -= 1;
        }
        let test_start = frames - test;
        let val_end = if test > 0 { test_start - gap } else { frames };
        let val_start = val_end - val;
        let train_end = if val > 0 { val_start - gap } else { val_end };
        // With no validation block, the gap before the test block follows training.
        let train_end = if val == 0 && test > 0 {
            test_start - gap
        } else {
            train_end
        };
        Self {
            frames,
            train_end,
            val_start,
            val_end,
            test_start,
        }
    }

    /// The split of the frame at `position`, `None` in a gap (or past the end).
    #[must_use]
    pub fn split_of(&self, position: usize) -> Option<Split> {
        if position < self.train_end {
            Some(Split::Train)
        } else if (self.val_start..self.val_end).contains(&position) {
            Some(Split::Val)
        } else if (self.test_start..self.frames).contains(&position) {
            Some(Split::Test)
        } else {
            None
        }
    }
}

/// The split of each of `count` sequences, drawn with `seed`: `round(fraction × count)`
/// sequences test and validate, each asked-for split getting at least one sequence where
/// there are enough (three for a test split, two for validation) and training keeping at
/// least one.
#[must_use]
pub fn sequence_splits(count: usize, fractions: SplitFractions, seed: u64) -> Vec<Split> {
    let share = |f: f64, enough: usize| {
        let n = (f * count as f64).round() as usize;
        if f > 0.0 && count >= enough {
            n.max(1)
        } else {
            n
        }
    };
    let mut test = share(fractions.test, 3);
    let mut val = share(fractions.val, 2);
    while test > 0 && test + val >= count {
        test -= 1;
    }
    while val > 0 && test + val >= count {
        val -= 1;
    }
    let mut order: Vec<usize> = (0..count).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let mut splits = vec![Split::Train; count];
    for (rank, &sequence) in order.iter().enumerate() {
        if rank < test {
            splits[sequence] = Split::Test;
        } else if rank < test + val {
            splits[sequence] = Split::Val;
        }
    }
    splits
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractions_parse_and_bad_ones_are_refused() {
        let f: SplitFractions = "val=0.15,test=0.1".parse().unwrap_or(SplitFractions {
            val: 9.0,
            test: 9.0,
        });
        assert!((f.val - 0.15).abs() < 1e-12 && (f.test - 0.1).abs() < 1e-12);
        for bad in ["val=1.5", "val=x", "train=0.5", "val=0.6,test=0.5", "val"] {
            assert!(bad.parse::<SplitFractions>().is_err(), "{bad}");
        }
    }

    #[test]
    fn blocks_are_contiguous_in_order_with_gaps() {
        let blocks = FrameBlocks::new(100, SplitFractions::DATASET_DEFAULT, 2);
        let splits: Vec<Option<Split>> = (0..100).map(|p| blocks.split_of(p)).collect();
        let count = |s| splits.iter().filter(|x| **x == Some(s)).count();
        assert_eq!(
            (count(Split::Train), count(Split::Val), count(Split::Test)),
            (71, 15, 10)
        );
        assert_eq!(splits.iter().filter(|x| x.is_none()).count(), 4);
        // Train, gap, val, gap, test: never back to an earlier split.
        let order: Vec<Split> = splits.iter().flatten().copied().collect();
        assert!(order.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(splits[70], Some(Split::Train));
        assert_eq!((splits[71], splits[72]), (None, None));
        assert_eq!(splits[99], Some(Split::Test));
    }

    #[test]
    fn few_frames_keep_training_and_drop_test_first() {
        let blocks = FrameBlocks::new(4, SplitFractions::DATASET_DEFAULT, 1);
        let splits: Vec<Option<Split>> = (0..4).map(|p| blocks.split_of(p)).collect();
        assert_eq!(
            splits,
            vec![
                Some(Split::Train),
                Some(Split::Train),
                None,
                Some(Split::Val)
            ]
        );
        assert_eq!(splits[0], Some(Split::Train));
        assert!(!splits.contains(&Some(Split::Test)));
        let one = FrameBlocks::new(1, SplitFractions::DATASET_DEFAULT, 1);
        assert_eq!(one.split_of(0), Some(Split::Train));
        let no_val = FrameBlocks::new(
            20,
            SplitFractions {
                val: 0.0,
                test: 0.2,
            },
            2,
        );
        assert_eq!(no_val.split_of(15), None);
        assert_eq!(no_val.split_of(16), Some(Split::Test));
        assert_eq!(no_val.split_of(13), Some(Split::Train));
    }

    #[test]
    fn sequences_split_whole_seeded_with_at_least_one_each() {
        let three = sequence_splits(3, SplitFractions::DATASET_DEFAULT, 1);
        let mut sorted = three.clone();
        sorted.sort();
        assert_eq!(sorted, vec![Split::Train, Split::Val, Split::Test]);
        assert_eq!(
            three,
            sequence_splits(3, SplitFractions::DATASET_DEFAULT, 1)
        );
        let hundred = sequence_splits(100, SplitFractions::DATASET_DEFAULT, 7);
        let count = |s| hundred.iter().filter(|x| **x == s).count();
        assert_eq!(
            (count(Split::Train), count(Split::Val), count(Split::Test)),
            (75, 15, 10)
        );
        assert_ne!(
            hundred,
            sequence_splits(100, SplitFractions::DATASET_DEFAULT, 8)
        );
        assert_eq!(
            sequence_splits(1, SplitFractions::DATASET_DEFAULT, 1),
            vec![Split::Train]
        );
        let two = sequence_splits(2, SplitFractions::DATASET_DEFAULT, 1);
        assert!(two.contains(&Split::Train) && two.contains(&Split::Val));
    }
}
