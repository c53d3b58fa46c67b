//! The 21 semantic classes of 360BEV-Matterport (void included): ids, names and a display palette.
//! Owns the class table only; no metrics, no colour-mapping of images.

use serde::{Deserialize, Serialize};

/// Number of classes, void included.
pub const NUM_CLASSES: usize = 21;

/// Id of the void class.
pub const VOID: u8 = 0;

/// One entry of the class table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassInfo {
    pub id: u8,
    pub name: &'static str,
    /// Display colour, sRGB.
    pub rgb: [u8; 3],
}

const fn class(id: u8, name: &'static str, rgb: [u8; 3]) -> ClassInfo {
    ClassInfo { id, name, rgb }
}

/// The class table, indexed by id (`CLASSES[k].id == k`).
pub const CLASSES: [ClassInfo; NUM_CLASSES] = [
    class(0, "void", [0, 0, 0]),
    class(1, "wall", [174, 199, 232]),
    class(2, "floor", [152, 223, 138]),
    class(3, "chair", [31, 119, 180]),
    class(4, "door", [255, 187, 120]),
    class(5, "table", [188, 189, 34]),
    class(6, "picture", [140, 86, 75]),
    class(7, "furniture", [255, 152, 150]),
    class(8, "objects", [214, 39, 40]),
    class(9, "window", [197, 176, 213]),
    class(10, "sofa", [148, 103, 189]),
    class(11, "bed", [196, 156, 148]),
    class(12, "sink", [23, 190, 207]),
    class(13, "stairs", [247, 182, 210]),
    class(14, "ceiling", [219, 219, 141]),
    class(15, "toilet", [255, 127, 14]),
    class(16, "mirror", [0, 128, 128]),
    class(17, "shower", [44, 160, 44]),
    class(18, "bathtub", [112, 128, 144]),
    class(19, "counter", [227, 119, 194]),
    class(20, "shelving", [82, 84, 163]),
];

/// The class with this id, `None` outside 0..21.
pub fn class_info(id: u8) -> Option<&'static ClassInfo> {
    CLASSES.get(id as usize)
}

/// The name of class `id`, `None` outside 0..21.
pub fn class_name(id: u8) -> Option<&'static str> {
    class_info(id).map(|c| c.name)
}

/// The display colour of class `id`; ids outside the table get magenta so that they stand out.
pub fn class_rgb(id: u8) -> [u8; 3] {
    class_info(id).map_or([255, 0, 255], |c| c.rgb)
}

/// The id of the class with this name (case-sensitive), if any.
pub fn class_id(name: &str) -> Option<u8> {
    CLASSES.iter().find(|c| c.name == name).map(|c| c.id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_indexed_by_id_and_names_match_conventions() {
        for (k, c) in CLASSES.iter().enumerate() {
            assert_eq!(c.id as usize, k);
            assert_eq!(class_id(c.name), Some(c.id));
        }
        assert_eq!(class_name(0), Some("void"));
        assert_eq!(class_name(13), Some("stairs"));
        assert_eq!(class_name(20), Some("shelving"));
        assert_eq!(class_name(21), None);
        assert_eq!(class_rgb(200), [255, 0, 255]);
    }

    #[test]
    fn palette_is_distinct() {
        for a in &CLASSES {
            for b in &CLASSES {
                if a.id < b.id {
                    let d2: i32 = (0..3).map(|i| (a.rgb[i] as i32 - b.rgb[i] as i32).pow(2)).sum();
                    assert!(d2 >= 30 * 30, "{} and {} look alike", a.name, b.name);
                }
            }
            assert_ne!(a.rgb, [255, 0, 255]);
        }
    }
}
