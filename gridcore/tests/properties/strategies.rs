//! Point-set strategies for the property tests, with their ranges in one place.

use proptest::prelude::*;

/// Coordinates beyond the grid on every side (the grid is x in [-50.05, 50.05), y in
/// (-25.05, 25.05]).
pub const X_RANGE: std::ops::Range<f32> = -60.0..60.0;
pub const Y_RANGE: std::ops::Range<f32> = -30.0..30.0;
pub const Z_RANGE: std::ops::Range<f32> = -3.0..4.0;
pub const MAX_POINTS: usize = 40;

fn z() -> impl Strategy<Value = f32> {
    Z_RANGE
}

fn intensity() -> impl Strategy<Value = f32> {
    0.0f32..1.0
}

/// A point somewhere in or around the grid.
fn anywhere() -> impl Strategy<Value = [f32; 4]> {
    (X_RANGE, Y_RANGE, z(), intensity()).prop_map(|(x, y, z, i)| [x, y, z, i])
}

/// A point exactly on a cell border in x, y or both (as exactly as f32 allows).
fn on_border() -> impl Strategy<Value = [f32; 4]> {
    (
        0i32..=1001,
        0i32..=501,
        0u8..3,
        X_RANGE,
        Y_RANGE,
        z(),
        intensity(),
    )
        .prop_map(|(c, r, which, x, y, z, i)| {
            let bx = (-50.05 + 0.1 * c as f64) as f32;
            let by = (25.05 - 0.1 * r as f64) as f32;
            match which {
                0 => [bx, y, z, i],
                1 => [x, by, z, i],
                _ => [bx, by, z, i],
            }
        })
}

/// A point inside the sensor's own cell, or at the origin itself.
fn sensor_cell() -> impl Strategy<Value = [f32; 4]> {
    prop_oneof![
        (-0.049f32..0.049, -0.049f32..0.049, z(), intensity())
            .prop_map(|(x, y, z, i)| [x, y, z, i]),
        (z(), intensity()).prop_map(|(z, i)| [0.0, 0.0, z, i]),
        Just([0.0, 0.0, 0.0, 0.0]),
    ]
}

/// A point very far away (1e6 m), in any direction.
fn far() -> impl Strategy<Value = [f32; 4]> {
    (-1.0f32..1.0, -1.0f32..1.0, z(), intensity())
        .prop_filter("direction", |(a, b, _, _)| a.abs() + b.abs() > 1e-3)
        .prop_map(|(a, b, z, i)| {
            let n = (a * a + b * b).sqrt();
            [a / n * 1e6, b / n * 1e6, z, i]
        })
}

/// A point with a NaN or infinite field.
fn non_finite() -> impl Strategy<Value = [f32; 4]> {
    (
        anywhere(),
        0usize..4,
        prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)],
    )
        .prop_map(|(mut p, k, v)| {
            p[k] = v;
            p
        })
}

/// Mixed point sets: mostly ordinary points, with every special kind represented.
pub fn point_set() -> impl Strategy<Value = Vec<[f32; 4]>> {
    let point = prop_oneof![
        6 => anywhere(),
        2 => on_border(),
        1 => sensor_cell(),
        1 => far(),
        1 => non_finite(),
    ];
    prop::collection::vec(point, 0..MAX_POINTS)
}

/// A height offset \[m\]: usually 0, sometimes the KITTI sensor height or an arbitrary value.
pub fn height_offset() -> impl Strategy<Value = f32> {
    prop_oneof![3 => Just(0.0f32), 1 => Just(1.73f32), 1 => -5.0f32..5.0]
}

/// Encodes points as a KITTI `.bin` buffer.
pub fn kitti_bytes(points: &[[f32; 4]]) -> Vec<u8> {
    points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}
