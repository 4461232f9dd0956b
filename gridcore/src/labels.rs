//! Label maps: SemanticKITTI raw labels -> the 19 SemanticKITTI training classes -> the 12
//! classes of the grid maps, as data. The defaults are built in; a std user may build a map
//! from SemanticKITTI's YAML `learning_map` instead ([`LabelMap::from_learning_map`]).

use crate::Error;

/// Number of semantic classes of the grid maps.
pub const CLASSES: usize = 12;
/// Class id of an unlabeled cell or point.
pub const UNLABELED: u8 = 255;
/// Raw labels a map covers: `0..RAW_LABELS` (SemanticKITTI uses 0 to 259); any other raw label
/// maps to [`UNLABELED`].
pub const RAW_LABELS: usize = 260;
/// First raw label of SemanticKITTI's moving classes (252 to 259).
pub const FIRST_MOVING_RAW: u16 = 252;

/// The 12 classes, by id.
pub const CLASS_NAMES: [&str; CLASSES] = [
    "vehicle",
    "person",
    "two-wheel",
    "rider",
    "road",
    "sidewalk",
    "other-ground",
    "building",
    "object",
    "vegetation",
    "trunk",
    "terrain",
];

/// Encoding weight of each class: 5 for the small dynamic classes, 1 for the rest.
pub const CLASS_WEIGHTS: [u32; CLASSES] = [5, 5, 5, 5, 1, 1, 1, 1, 1, 1, 1, 1];

/// SemanticKITTI's 19 training classes (ids 1 to 19; 0 is unlabeled), by id.
pub const TRAINING_CLASS_NAMES: [&str; 20] = [
    "unlabeled",
    "car",
    "bicycle",
    "motorcycle",
    "truck",
    "other-vehicle",
    "person",
    "bicyclist",
    "motorcyclist",
    "road",
    "parking",
    "sidewalk",
    "other-ground",
    "building",
    "fence",
    "vegetation",
    "trunk",
    "terrain",
    "pole",
    "traffic-sign",
];

/// Training class (0 to 19) -> grid-map class (0 to 11, or [`UNLABELED`]).
pub const TRAINING_TO_CLASS: [u8; 20] = [
    UNLABELED, // unlabeled
    0,         // car -> vehicle
    2,         // bicycle -> two-wheel
    2,         // motorcycle -> two-wheel
    0,         // truck -> vehicle
    0,         // other-vehicle -> vehicle
    1,         // person
    3,         // bicyclist -> rider
    3,         // motorcyclist -> rider
    4,         // road
    6,         // parking -> other-ground
    5,         // sidewalk
    6,         // other-ground
    7,         // building
    8,         // fence -> object
    9,         // vegetation
    10,        // trunk
    11,        // terrain
    8,         // pole -> object
    8,         // traffic-sign -> object
];

/// SemanticKITTI's default `learning_map`: raw label -> training class. Raw labels not listed
/// map to 0 (unlabeled).
pub const SEMANTICKITTI_LEARNING_MAP: [(u16, u8); 34] = [
    (0, 0),
    (1, 0),
    (10, 1),
    (11, 2),
    (13, 5),
    (15, 3),
    (16, 5),
    (18, 4),
    (20, 5),
    (30, 6),
    (31, 7),
    (32, 8),
    (40, 9),
    (44, 10),
    (48, 11),
    (49, 12),
    (50, 13),
    (51, 14),
    (52, 0),
    (60, 9),
    (70, 15),
    (71, 16),
    (72, 17),
    (80, 18),
    (81, 19),
    (99, 0),
    (252, 1),
    (253, 7),
    (254, 6),
    (255, 8),
    (256, 5),
    (257, 5),
    (258, 4),
    (259, 5),
];

/// A raw-label -> class table with a moving flag per raw label.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelMap {
    class: [u8; RAW_LABELS],
}

impl Default for LabelMap {
    fn default() -> Self {
        // The default table is valid by construction.
        Self::from_learning_map(&SEMANTICKITTI_LEARNING_MAP).unwrap_or(Self {
            class: [UNLABELED; RAW_LABELS],
        })
    }
}

impl LabelMap {
    /// Builds the map from a SemanticKITTI-style `learning_map` (raw label -> training class
    /// 0 to 19), composed with [`TRAINING_TO_CLASS`]. Fails with [`Error::InvalidConfig`] for a
    /// raw label `>= RAW_LABELS` or a training class `> 19`.
    pub fn from_learning_map(pairs: &[(u16, u8)]) -> Result<Self, Error> {
        let mut class = [UNLABELED; RAW_LABELS];
        for &(raw, train) in pairs {
            let slot = class
                .get_mut(usize::from(raw))
                .ok_or(Error::InvalidConfig)?;
            *slot = *TRAINING_TO_CLASS
                .get(usize::from(train))
                .ok_or(Error::InvalidConfig)?;
        }
        Ok(Self { class })
    }

    /// Builds the map directly from raw label -> class pairs (class 0 to 11 or 255).
    pub fn from_classes(pairs: &[(u16, u8)]) -> Result<Self, Error> {
        let mut class = [UNLABELED; RAW_LABELS];
        for &(raw, c) in pairs {
            if usize::from(c) >= CLASSES && c != UNLABELED {
                return Err(Error::InvalidConfig);
            }
            *class
                .get_mut(usize::from(raw))
                .ok_or(Error::InvalidConfig)? = c;
        }
        Ok(Self { class })
    }

    /// Class of a SemanticKITTI label word (semantic label in the lower 16 bits, instance id in
    /// the upper 16).
    #[inline(always)]
    pub fn class_of(&self, label: u32) -> u8 {
        let raw = (label & 0xffff) as usize;
        self.class.get(raw).copied().unwrap_or(UNLABELED)
    }

    /// Returns true when the label word's semantic label is one of the moving classes (252-259).
    #[inline(always)]
    pub fn is_moving(label: u32) -> bool {
        (label & 0xffff) as u16 >= FIRST_MOVING_RAW && (label & 0xffff) as u16 <= 259
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_map_matches_the_class_table() {
        let m = LabelMap::default();
        let expect: [(&[u16], u8); 13] = [
            (&[10, 13, 16, 18, 20, 252, 256, 257, 258, 259], 0),
            (&[30, 254], 1),
            (&[11, 15], 2),
            (&[31, 32, 253, 255], 3),
            (&[40, 60], 4),
            (&[48], 5),
            (&[49, 44], 6),
            (&[50], 7),
            (&[51, 80, 81], 8),
            (&[70], 9),
            (&[71], 10),
            (&[72], 11),
            (&[0, 1, 52, 99, 2, 251, 300, 65535], UNLABELED),
        ];
        for (raws, class) in expect {
            for &raw in raws {
                assert_eq!(m.class_of(u32::from(raw) | 7 << 16), class, "raw {raw}");
            }
        }
        assert!(
            LabelMap::is_moving(252 | 3 << 16)
                && !LabelMap::is_moving(10)
                && !LabelMap::is_moving(260)
        );
        assert_eq!(
            LabelMap::from_learning_map(&[(260, 1)]),
            Err(Error::InvalidConfig)
        );
        assert_eq!(
            LabelMap::from_learning_map(&[(10, 20)]),
            Err(Error::InvalidConfig)
        );
    }
}
