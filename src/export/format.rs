//! The label formats an export can write, as `--formats` names them.

/// One label format of the export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, clap::ValueEnum)]
pub enum Format {
    /// `coco.json`: COCO keypoints.
    Coco,
    /// `yolo/`: Ultralytics YOLO-pose.
    Yolo,
    /// `hourglass/`: the stacked-hourglass trainer's layout.
    Hourglass,
    /// `bop/`: BOP camera and object poses.
    Bop,
    /// `frames.jsonl`: kpa's full per-frame record.
    Frames,
    /// `shape_model/`: each instance's 3D keypoint model.
    ShapeModel,
}

impl Format {
    /// Every format, in the order the export writes them.
    pub const ALL: [Self; 6] = [
        Self::Coco,
        Self::Yolo,
        Self::Hourglass,
        Self::Bop,
        Self::Frames,
        Self::ShapeModel,
    ];

    /// The name on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Coco => "coco",
            Self::Yolo => "yolo",
            Self::Hourglass => "hourglass",
            Self::Bop => "bop",
            Self::Frames => "frames",
            Self::ShapeModel => "shape-model",
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// A set of formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Formats(u8);

impl Formats {
    /// Every format.
    pub const ALL: Self = Self(0b11_1111);

    /// Whether `format` is in the set.
    #[must_use]
    pub fn contains(self, format: Format) -> bool {
        self.0 & format.bit() != 0
    }

    /// The set with `format` added.
    #[must_use]
    pub fn with(self, format: Format) -> Self {
        Self(self.0 | format.bit())
    }

    /// Whether the set is empty.
    #[must_use]
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The formats of a `--formats` list.
    #[must_use]
    pub fn of(choices: &[FormatChoice]) -> Self {
        choices
            .iter()
            .fold(Self::default(), |set, choice| match choice {
                FormatChoice::All => Self::ALL,
                FormatChoice::One(format) => set.with(*format),
            })
    }

    /// Parses a comma-separated list (`all` for every format); an empty list is refused.
    pub fn parse(list: &str) -> Result<Self, UnknownFormat> {
        let choices = list
            .split(',')
            .map(|name| FormatChoice::parse(name.trim()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::of(&choices))
    }
}

/// One entry of a `--formats` list: a format, or `all`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatChoice {
    /// Every format.
    All,
    /// One format.
    One(Format),
}

/// A `--formats` entry names no format.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown format {name:?}; choose from all, {}", Format::ALL.map(Format::name).join(", "))]
pub struct UnknownFormat {
    /// The entry as given.
    pub name: String,
}

impl FormatChoice {
    /// Parses one entry, as clap does for each comma-separated part of `--formats`.
    pub fn parse(name: &str) -> Result<Self, UnknownFormat> {
        if name == "all" {
            return Ok(Self::All);
        }
        <Format as clap::ValueEnum>::from_str(name, false)
            .map(Self::One)
            .map_err(|_| UnknownFormat {
                name: name.to_owned(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_parse_into_sets_and_unknown_or_empty_names_are_refused() {
        let set = Formats::parse("coco, shape-model").unwrap();
        assert!(set.contains(Format::Coco) && set.contains(Format::ShapeModel));
        assert!(!set.contains(Format::Yolo));
        assert_eq!(Formats::parse("yolo,all").unwrap(), Formats::ALL);
        for format in Format::ALL {
            assert_eq!(
                <Format as clap::ValueEnum>::from_str(format.name(), false),
                Ok(format)
            );
        }
        let error = Formats::parse("coco,yaml").unwrap_err();
        assert!(error.to_string().contains("\"yaml\""), "{error}");
        assert!(Formats::parse("").is_err());
    }
}
