//! The label table of docs/definitions.md, written out by hand for the tests' references (never gridcore's
//! maps): the 12-class id of a SemanticKITTI label word, and the class weights.

// Each test binary that includes this module uses a part of it.
#![allow(dead_code)]

/// Class id of an unlabeled cell.
pub const UNLABELED: u8 = 255;
/// Number of classes.
pub const CLASSES: usize = 12;
/// The weights of that table: 5 for vehicle, person, two-wheel and rider, 1 for the others.
pub const WEIGHT: [u32; CLASSES] = [5, 5, 5, 5, 1, 1, 1, 1, 1, 1, 1, 1];

/// The class of a label word (semantic label in the lower 16 bits), 255 for unlabeled and
/// unknown labels.
pub fn class_of_raw(word: u32) -> u8 {
    match word & 0xFFFF {
        10 | 13 | 16 | 18 | 20 | 252 | 256..=259 => 0,
        30 | 254 => 1,
        11 | 15 => 2,
        31 | 32 | 253 | 255 => 3,
        40 | 60 => 4,
        48 => 5,
        44 | 49 => 6,
        50 => 7,
        51 | 80 | 81 => 8,
        70 => 9,
        71 => 10,
        72 => 11,
        _ => UNLABELED,
    }
}

/// Raw labels 252-259 are the moving classes.
pub fn is_moving(word: u32) -> bool {
    (252..=259).contains(&(word & 0xFFFF))
}

/// The class with the largest weight x count, ties to the lower id, 255 when nothing counted.
pub fn argmax(n: &[u32; CLASSES]) -> u8 {
    let mut best = UNLABELED;
    let mut score = 0;
    for k in 0..CLASSES {
        if n[k] * WEIGHT[k] > score {
            score = n[k] * WEIGHT[k];
            best = k as u8;
        }
    }
    best
}
