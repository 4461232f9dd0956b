//! A batch of scans in one run gives each scan's classes as a run of its own, and the
//! probabilities are the softmax of the logits (checked against an f64 softmax written here).

use gridcore::{GridLayers, CELLS, CLASSES, LAYERS_LEN};
mod common;

use gridinfer::{Error, Segmenter};

fn segmenter() -> Segmenter {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/demo-m3l-ido.onnx");
    Segmenter::try_new(model.as_ref(), common::options().with_intra_threads(2)).unwrap()
}

/// Layer values from a small generator: counts for observability, heights and intensities
/// elsewhere, NaN (no data) in some cells.
fn layers(seed: u64) -> Vec<f32> {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..LAYERS_LEN)
        .map(|i| {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (x >> 40) as f32 / (1u64 << 24) as f32;
            match (i / CELLS, x % 7) {
                (_, 0) => f32::NAN,
                (3, _) => (u * 40.0).floor(),
                (0, _) => u,
                _ => u * 4.0 - 2.0,
            }
        })
        .collect()
}

#[test]
fn a_batch_gives_each_scans_classes_and_softmax_probabilities() {
    let mut seg = segmenter();
    let (a, b) = (layers(1), layers(2));
    let (va, vb) = (GridLayers::new(&a).unwrap(), GridLayers::new(&b).unwrap());
    let mut single = vec![0u8; 2 * CELLS];
    seg.segment(&va, &mut single[..CELLS]).unwrap();
    seg.segment(&vb, &mut single[CELLS..]).unwrap();
    assert_ne!(single[..CELLS], single[CELLS..], "two different scans");

    let mut classes = vec![0u8; 2 * CELLS];
    let mut probs = vec![0f32; 2 * CLASSES * CELLS];
    seg.segment_batch(&[va, vb], &mut classes, Some(&mut probs))
        .unwrap();
    let same = classes.iter().zip(&single).filter(|(x, y)| x == y).count();
    // The batch runs other kernels than two single runs: allow rounding to flip a tied cell.
    assert!(
        same as f64 >= 0.9999 * (2 * CELLS) as f64,
        "{} of {} cells differ between the batch and single runs",
        2 * CELLS - same,
        2 * CELLS
    );

    let mut logits = vec![0f32; CLASSES * CELLS];
    let mut worst = 0f64;
    for (scan, view) in [va, vb].iter().enumerate() {
        seg.logits(view, &mut logits).unwrap();
        let p = &probs[scan * CLASSES * CELLS..][..CLASSES * CELLS];
        for cell in 0..CELLS {
            let l: Vec<f64> = (0..CLASSES)
                .map(|k| f64::from(logits[k * CELLS + cell]))
                .collect();
            let max = l.iter().cloned().fold(f64::MIN, f64::max);
            let sum: f64 = l.iter().map(|v| (v - max).exp()).sum();
            for k in 0..CLASSES {
                let want = (l[k] - max).exp() / sum;
                worst = worst.max((f64::from(p[k * CELLS + cell]) - want).abs());
            }
        }
    }
    assert!(worst < 1e-5, "probabilities off by {worst}");
}

#[test]
fn short_buffers_and_empty_batches() {
    let mut seg = segmenter();
    let a = layers(3);
    let va = GridLayers::new(&a).unwrap();
    let mut classes = vec![0u8; 2 * CELLS - 1];
    let e = seg
        .segment_batch(&[va, va], &mut classes, None)
        .unwrap_err();
    assert!(matches!(e, Error::Buffer(_)), "{e}");
    let mut probs = vec![0f32; CLASSES * CELLS - 1];
    let e = seg
        .segment_batch(&[va], &mut classes, Some(&mut probs))
        .unwrap_err();
    assert!(e.to_string().contains("probability buffer"), "{e}");
    seg.segment_batch(&[], &mut [], None).unwrap();
}
