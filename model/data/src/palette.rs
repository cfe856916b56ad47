//! The 22 semantic classes of the CARLA dataset after the id-1 shift, with CARLA's colours.
//!
//! CARLA (0.9.10 to 0.9.13) tags pixels 0..=22: 0 Unlabeled, 1 Building, ..., 22 Terrain.
//! The dataset stores the tag in the red channel and the models use `max(tag - 1, 0)`, so
//! class 0 is Building (and Unlabeled folds into it) and class 21 is Terrain. The colours are
//! CARLA's own `CityScapesPalette` colours of the tag each class came from. The node, rerun
//! logging and the contact sheet all take names and colours from here.

/// Number of semantic classes the models predict.
pub const NUM_CLASSES: usize = 22;

/// One semantic class: its id after the shift, the CARLA tag it came from, name and colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassInfo {
    /// Class id used by the models (`carla_tag - 1`, clamped at 0).
    pub id: u8,
    /// CARLA semantic tag as stored in the red channel of `segmentation_NNN.png`.
    pub carla_tag: u8,
    /// CARLA's name of the tag.
    pub name: &'static str,
    /// CARLA's display colour (RGB).
    pub color: [u8; 3],
}

/// The 22 classes, indexed by class id.
pub const CLASSES: [ClassInfo; NUM_CLASSES] = [
    class(0, "Building", [70, 70, 70]),
    class(1, "Fence", [100, 40, 40]),
    class(2, "Other", [55, 90, 80]),
    class(3, "Pedestrian", [220, 20, 60]),
    class(4, "Pole", [153, 153, 153]),
    class(5, "RoadLine", [157, 234, 50]),
    class(6, "Road", [128, 64, 128]),
    class(7, "SideWalk", [244, 35, 232]),
    class(8, "Vegetation", [107, 142, 35]),
    class(9, "Vehicles", [0, 0, 142]),
    class(10, "Wall", [102, 102, 156]),
    class(11, "TrafficSign", [220, 220, 0]),
    class(12, "Sky", [70, 130, 180]),
    class(13, "Ground", [81, 0, 81]),
    class(14, "Bridge", [150, 100, 100]),
    class(15, "RailTrack", [230, 150, 140]),
    class(16, "GuardRail", [180, 165, 180]),
    class(17, "TrafficLight", [250, 170, 30]),
    class(18, "Static", [110, 190, 160]),
    class(19, "Dynamic", [170, 120, 50]),
    class(20, "Water", [45, 60, 150]),
    class(21, "Terrain", [145, 170, 100]),
];

const fn class(id: u8, name: &'static str, color: [u8; 3]) -> ClassInfo {
    ClassInfo {
        id,
        carla_tag: id + 1,
        name,
        color,
    }
}

/// Class ids by name, for code that places things of a given class.
pub mod ids {
    pub const BUILDING: u8 = 0;
    pub const FENCE: u8 = 1;
    pub const OTHER: u8 = 2;
    pub const PEDESTRIAN: u8 = 3;
    pub const POLE: u8 = 4;
    pub const ROAD_LINE: u8 = 5;
    pub const ROAD: u8 = 6;
    pub const SIDEWALK: u8 = 7;
    pub const VEGETATION: u8 = 8;
    pub const VEHICLES: u8 = 9;
    pub const WALL: u8 = 10;
    pub const TRAFFIC_SIGN: u8 = 11;
    pub const SKY: u8 = 12;
    pub const GROUND: u8 = 13;
    pub const BRIDGE: u8 = 14;
    pub const RAIL_TRACK: u8 = 15;
    pub const GUARD_RAIL: u8 = 16;
    pub const TRAFFIC_LIGHT: u8 = 17;
    pub const STATIC: u8 = 18;
    pub const DYNAMIC: u8 = 19;
    pub const WATER: u8 = 20;
    pub const TERRAIN: u8 = 21;
}

/// Class id from the red channel of a CARLA segmentation PNG (`tag - 1`, clamped at 0).
pub fn class_from_carla_tag(tag: u8) -> u8 {
    tag.saturating_sub(1)
}

/// The red-channel value that encodes `class_id` in a CARLA segmentation PNG.
pub fn carla_tag_from_class(class_id: u8) -> u8 {
    class_id.saturating_add(1)
}

/// Colour of a class id; ids outside the 22 classes are drawn black.
pub fn class_color(class_id: u8) -> [u8; 3] {
    CLASSES
        .get(class_id as usize)
        .map_or([0, 0, 0], |c| c.color)
}

/// Name of a class id, `None` outside the 22 classes.
pub fn class_name(class_id: u8) -> Option<&'static str> {
    CLASSES.get(class_id as usize).map(|c| c.name)
}

/// Colours a class-id image (row-major ids) into interleaved RGB bytes.
pub fn colorize(class_ids: &[u8]) -> Vec<u8> {
    class_ids.iter().flat_map(|&id| class_color(id)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_indices_and_tags_are_shifted() {
        for (i, c) in CLASSES.iter().enumerate() {
            assert_eq!(c.id as usize, i);
            assert_eq!(c.carla_tag, c.id + 1);
            assert_eq!(class_from_carla_tag(carla_tag_from_class(c.id)), c.id);
        }
        assert_eq!(class_from_carla_tag(0), 0, "Unlabeled folds into class 0");
        assert_eq!(class_name(ids::TERRAIN), Some("Terrain"));
        assert_eq!(class_name(ids::ROAD), Some("Road"));
        assert_eq!(class_color(ids::SKY), [70, 130, 180]);
        assert_eq!(class_color(200), [0, 0, 0]);
    }

    #[test]
    fn colours_are_distinct() {
        for (a, ca) in CLASSES.iter().enumerate() {
            for cb in &CLASSES[a + 1..] {
                assert_ne!(ca.color, cb.color, "{} vs {}", ca.name, cb.name);
            }
        }
    }
}
