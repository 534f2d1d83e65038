//! The TUM RGB-D benchmark's cameras: its list files name the recording they came from in
//! a header comment (`# file: 'rgbd_dataset_freiburg1_rpy.bag'`), and the benchmark
//! publishes each of its three Kinects' calibrated colour intrinsics (the depth images are
//! registered to the colour camera). kpa uses them when a TUM recording has no
//! calibration file, instead of ElasticFusion's defaults.

use crate::model::Intrinsics;

/// One of the benchmark's cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TumCamera {
    /// `freiburg1`: fx 517.3, fy 516.5, cx 318.6, cy 255.3.
    Freiburg1,
    /// `freiburg2`: fx 520.9, fy 521.0, cx 325.1, cy 249.7.
    Freiburg2,
    /// `freiburg3`: fx 535.4, fy 539.2, cx 320.1, cy 247.6.
    Freiburg3,
}

impl TumCamera {
    /// The camera a list file's header comments name (`freiburg1`, `freiburg2` or
    /// `freiburg3` in a `#` line before the first entry), if any.
    #[must_use]
    pub fn from_list_header(text: &str) -> Option<Self> {
        text.lines()
            .map(str::trim_start)
            .take_while(|line| line.is_empty() || line.starts_with('#'))
            .find_map(|line| {
                let at = line.find("freiburg")?;
                match line[at + "freiburg".len()..].chars().next()? {
                    '1' => Some(Self::Freiburg1),
                    '2' => Some(Self::Freiburg2),
                    '3' => Some(Self::Freiburg3),
                    _ => None,
                }
            })
    }

    /// The benchmark's name for the camera.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Freiburg1 => "freiburg1",
            Self::Freiburg2 => "freiburg2",
            Self::Freiburg3 => "freiburg3",
        }
    }

    /// The published colour intrinsics, at the benchmark's 640×480 (lens distortion,
    /// which the benchmark also publishes for freiburg1 and 2, is not modelled).
    #[must_use]
    pub fn intrinsics(self) -> Intrinsics {
        let (fx_px, fy_px, cx_px, cy_px) = match self {
            Self::Freiburg1 => (517.3, 516.5, 318.6, 255.3),
            Self::Freiburg2 => (520.9, 521.0, 325.1, 249.7),
            Self::Freiburg3 => (535.4, 539.2, 320.1, 247.6),
        };
        Intrinsics {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            width_px: 640,
            height_px: 480,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_benchmarks_header_names_its_camera() {
        let list = "# depth maps\n# file: 'rgbd_dataset_freiburg1_rpy.bag'\n# timestamp filename\n1305031229.728 depth/1305031229.728.png\n";
        assert_eq!(
            TumCamera::from_list_header(list),
            Some(TumCamera::Freiburg1)
        );
        let fr3 = "# file: 'rgbd_dataset_freiburg3_long_office_household.bag'\n";
        assert_eq!(TumCamera::from_list_header(fr3), Some(TumCamera::Freiburg3));
        let k = TumCamera::from_list_header(fr3).map(TumCamera::intrinsics);
        assert!(k.is_some_and(|k| (k.fx_px - 535.4).abs() < 1e-12));
    }

    #[test]
    fn only_the_header_counts_and_unknown_cameras_are_none() {
        assert_eq!(
            TumCamera::from_list_header("# timestamp filename\n1.0 a.png\n"),
            None
        );
        assert_eq!(
            TumCamera::from_list_header("# file: 'freiburg4.bag'\n"),
            None
        );
        // A file name in the entries is not a header.
        assert_eq!(
            TumCamera::from_list_header("# depth\n1.0 depth/freiburg2.png\n"),
            None
        );
    }
}
