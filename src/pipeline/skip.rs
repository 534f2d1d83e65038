//! Why a labelling run passed over a frame, counted per reason in the run's summary. The
//! words for people are here and only here; `summary.json` keys its counts by them.

use std::collections::BTreeMap;

/// Why a frame was not labelled. Variants are in the alphabetical order of their words,
/// so that counts keyed by reason list as they always have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SkipReason {
    /// An image file the frame lists is missing.
    MissingImage,
    /// The frame has no colour image.
    NoColourImage,
    /// The trajectory has no pose for the frame.
    NoPose,
    /// The colour image could not be read or decoded.
    UnreadableColour,
    /// The depth image could not be read or decoded.
    UnreadableDepth,
}

impl SkipReason {
    /// The reason in words.
    #[must_use]
    pub fn words(self) -> &'static str {
        match self {
            Self::MissingImage => "missing image",
            Self::NoColourImage => "no colour image",
            Self::NoPose => "no pose",
            Self::UnreadableColour => "unreadable colour image",
            Self::UnreadableDepth => "unreadable depth image",
        }
    }
}

impl std::fmt::Display for SkipReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.words())
    }
}

/// Frames skipped, per reason.
pub type SkipCounts = BTreeMap<SkipReason, usize>;

/// Serialises counts as a map from the reasons' words.
pub fn serialize_counts<S: serde::Serializer>(
    counts: &SkipCounts,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_map(counts.iter().map(|(reason, n)| (reason.words(), n)))
}

/// A frame a labelling run could not label: the reason it is counted under, and the details.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameSkip {
    /// The reason.
    pub reason: SkipReason,
    /// What went wrong, naming the file.
    pub detail: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_sort_as_their_words() {
        let reasons = [
            SkipReason::MissingImage,
            SkipReason::NoColourImage,
            SkipReason::NoPose,
            SkipReason::UnreadableColour,
            SkipReason::UnreadableDepth,
        ];
        let mut words: Vec<&str> = reasons.iter().map(|r| r.words()).collect();
        words.sort_unstable();
        assert_eq!(words, reasons.map(SkipReason::words));
        assert!(reasons.windows(2).all(|w| w[0] < w[1]));
    }
}
