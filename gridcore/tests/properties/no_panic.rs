//! gridcore promises an error, never a panic, for any input: every public function here gets
//! arbitrary lengths, indices and configurations, in the test profile (overflow checks on, as
//! `overflow_checks_are_on` proves), and may only return. Storage whose `AsMut` slice shrinks
//! after the constructor checked it is covered too.

use gridcore::geometry::{grid_coords, Position};
use gridcore::{
    cell_of, encode_cell, CellIndex, ClassCounts, ConfusionMatrix, Error, GridLayers, GridMapper,
    LabelMap, Layer, MapperConfig, Mode, PointLayout, PolarConfig, PolarGrid, PolarLut, Select,
    StridedPoints, CELLS, CLASSES, CLASS_COUNTS_LEN, DEFAULT_LUT_LEN, LAYERS_LEN, SCRATCH_LEN,
};
use proptest::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// A buffer whose visible length is set from outside at any time, as a misbehaving `AsMut`
/// implementation could do.
struct Shrinking<T> {
    data: Vec<T>,
    visible: Arc<AtomicUsize>,
}

impl<T: Clone> Shrinking<T> {
    fn new(len: usize, value: T) -> (Self, Arc<AtomicUsize>) {
        let visible = Arc::new(AtomicUsize::new(len));
        let data = vec![value; len];
        (
            Self {
                data,
                visible: visible.clone(),
            },
            visible,
        )
    }
}

impl<T> Shrinking<T> {
    fn end(&self) -> usize {
        self.visible.load(Ordering::Relaxed).min(self.data.len())
    }
}

impl<T> AsRef<[T]> for Shrinking<T> {
    fn as_ref(&self) -> &[T] {
        &self.data[..self.end()]
    }
}

impl<T> AsMut<[T]> for Shrinking<T> {
    fn as_mut(&mut self) -> &mut [T] {
        let end = self.end();
        &mut self.data[..end]
    }
}

/// The default table in shrinkable storage, with the handle that sets its visible length.
type SharedLut = (std::sync::Mutex<PolarLut<Shrinking<u32>>>, Arc<AtomicUsize>);

/// The default table, built once for the whole binary.
fn shared_lut() -> &'static SharedLut {
    static LUT: OnceLock<SharedLut> = OnceLock::new();
    LUT.get_or_init(|| {
        let (buf, visible) = Shrinking::new(DEFAULT_LUT_LEN, 0u32);
        let lut = PolarLut::build(buf, PolarConfig::default()).expect("default table");
        (std::sync::Mutex::new(lut), visible)
    })
}

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        any::<f32>(),
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(0.0f32),
        Just(-0.0f32),
        Just(f32::MIN_POSITIVE),
        Just(1e-30f32),
        -100.0f32..100.0,
    ]
}

fn any_usize() -> impl Strategy<Value = usize> {
    prop_oneof![
        any::<usize>(),
        Just(usize::MAX),
        Just(usize::MAX / CLASSES),
        Just(CELLS),
        Just(CELLS - 1),
        0usize..2_000_000,
    ]
}

/// Lengths around the ones the functions check, far below them, and a little above.
fn len_near(need: usize) -> impl Strategy<Value = usize> {
    prop_oneof![
        Just(need),
        Just(need.saturating_sub(1)),
        Just(need + 1),
        0usize..64,
        0..need + 8,
    ]
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 48,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

#[test]
fn overflow_checks_are_on() {
    let max = std::hint::black_box(usize::MAX);
    assert!(
        std::panic::catch_unwind(|| max + std::hint::black_box(1)).is_err(),
        "this test binary must be built with overflow checks (the test profile)"
    );
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn geometry_and_labels_never_panic(
        x in any_f32(), y in any_f32(),
        xd in any::<f64>(), yd in any::<f64>(),
        row in any_usize(), col in any_usize(), index in any_usize(),
        pairs in prop::collection::vec((any::<u16>(), any::<u8>()), 0..40),
        label in any::<u32>(),
        counts in prop::collection::vec(any::<u16>(), 0..30),
        mode in ".{0,8}",
    ) {
        let _ = cell_of(x, y);
        let _ = grid_coords(xd, yd);
        let _ = Position { x: xd, y: yd }.cell();
        let _ = CellIndex::new(row, col);
        let _ = CellIndex::from_linear(index);
        // A hand-made index far outside the grid (the fields are public).
        let c = CellIndex { row, col };
        let _ = (c.linear(), c.center());
        let _ = LabelMap::from_learning_map(&pairs);
        let _ = LabelMap::from_classes(&pairs);
        let _ = LabelMap::default().class_of(label);
        let _ = LabelMap::is_moving(label);
        let _ = encode_cell(&counts);
        let _ = mode.parse::<Mode>();
    }

    #[test]
    fn points_and_layers_never_panic(
        data in prop::collection::vec(any::<u8>(), 0..200),
        count in any_usize(),
        stride in any_usize(), offs in prop::array::uniform4(any_usize()),
        i in any_usize(),
        layer_len in len_near(LAYERS_LEN),
        row in any_usize(), col in any_usize(),
    ) {
        let layout = PointLayout { stride, x: offs[0], y: offs[1], z: offs[2], intensity: offs[3] };
        let _ = layout.check();
        let _ = StridedPoints::from_kitti_bytes(&data);
        for count in [count, count % 16] {
            if let Ok(p) = StridedPoints::new(&data, count, layout) {
                let _ = (p.len(), p.is_empty(), p.layout(), p.get(i));
                let _ = p.iter().filter(|q| q.is_finite()).count();
                for (a, b) in [(i, count), (i % 8, i % 5), (count, i)] {
                    let r = p.range(a, b);
                    let e = p.every(a, b);
                    let _ = r.iter().chain(e.iter()).filter(|q| q.is_finite()).count();
                    let _ = (r.get(i), e.get(i % 4), e.len());
                }
            }
        }
        let buf = vec![0.0f32; layer_len];
        if let Ok(l) = GridLayers::new(&buf) {
            for layer in Layer::ALL {
                let _ = (l.layer(layer), l.get(layer, CellIndex { row, col }), l.as_slice());
                let _ = (layer.name(), layer.unit(), layer.empty_value(), layer.offset());
            }
        }
        let _ = GridLayers::EMPTY.get(Layer::Intensity, CellIndex { row, col });
    }

    #[test]
    fn polar_configuration_never_panics(
        azimuth_bins in prop_oneof![any::<u32>(), Just(0u32), 0u32..70_000],
        range_bin_m in any_f32(),
        len in 0usize..4096,
    ) {
        let cfg = PolarConfig { azimuth_bins, range_bin_m };
        let valid = cfg.check().is_ok();
        let _ = (cfg.range_bins(), cfg.bins());
        // Sampling a valid non-default table takes half a second: only invalid ones are built.
        if !valid {
            prop_assert_eq!(PolarLut::<Vec<u32>>::required_len(cfg).err(), Some(Error::InvalidConfig));
            prop_assert!(PolarLut::build(vec![0u32; len], cfg).is_err());
        }
        match PolarGrid::<Vec<f32>>::required_len(cfg) {
            Ok(need) => {
                prop_assert!(valid);
                prop_assert!(PolarGrid::new(vec![0.0f32; len.min(need - 1)], cfg).is_err());
            }
            Err(e) => prop_assert!(!valid && e == Error::InvalidConfig),
        }
    }

    #[test]
    fn class_counts_never_panic(
        count_len in len_near(CLASS_COUNTS_LEN),
        index in any_usize(),
        n_points in 0usize..20,
        n_labels in 0usize..20,
        out_len in len_near(CELLS),
        cells in prop::collection::vec(any_usize(), 0..8),
        shrink_to in len_near(CLASS_COUNTS_LEN),
        pts in prop::collection::vec(prop::array::uniform4(any_f32()), 0..20),
        labels in prop::collection::vec(any::<u32>(), 0..20),
    ) {
        let bytes: Vec<u8> = pts.iter().take(n_points).flatten().flat_map(|v| v.to_ne_bytes()).collect();
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let labels = &labels[..n_labels.min(labels.len())];
        let mut out = vec![0u8; out_len];
        if let Ok(mut c) = ClassCounts::new(vec![0u16; count_len]) {
            let r = c.add_points(&points, labels, &LabelMap::default(), None, Select::All);
            prop_assert_eq!(r.is_ok(), labels.len() == points.len());
            let _ = (c.cell(index), c.encode(&mut out), c.encode_over(&mut out));
            c.clear_cells(cells.iter().copied());
            c.clear();
        }
        // Storage that shrinks after `new`.
        let (buf, visible) = Shrinking::new(CLASS_COUNTS_LEN, 0u16);
        let mut c = ClassCounts::new(buf).unwrap();
        visible.store(shrink_to, Ordering::Relaxed);
        let _ = c.add_points(&points, labels, &LabelMap::default(), None, Select::Moving);
        let _ = (c.cell(index), c.encode(&mut out), c.encode_over(&mut out));
        c.clear_cells(cells.iter().copied());
        c.clear();
    }

    #[test]
    fn confusion_never_panics(
        gt_len in len_near(CELLS), pred_len in len_near(CELLS),
        values in any::<u8>(),
        big in prop_oneof![Just(u64::MAX), any::<u64>()],
        k in any_usize(),
        layer_len in len_near(LAYERS_LEN),
    ) {
        let gt = vec![values % 13; gt_len];
        let pred = vec![values; pred_len];
        let mut m = ConfusionMatrix::new();
        let _ = m.add(&gt, &pred);
        let layers = vec![1.0f32; layer_len];
        let view = GridLayers::new(&layers).unwrap_or(GridLayers::EMPTY);
        let r = m.add_observed(&gt, &pred, &view);
        prop_assert!(r.is_err() || (gt_len == CELLS && pred_len == CELLS && layer_len >= LAYERS_LEN));
        // The fields are public: any values, including ones that overflow a sum.
        let mut huge = ConfusionMatrix::new();
        huge.counts = [[big; CLASSES]; CLASSES];
        huge.unpredicted = [big; CLASSES];
        m.merge(&huge);
        m.merge(&huge);
        let _ = (m.tp_fp_fn(k), m.iou(k), m.miou(), m.total());
        for c in 0..CLASSES {
            let _ = (m.tp_fp_fn(c), m.iou(c));
        }
    }

    #[test]
    fn mapper_never_panics_even_when_its_storage_shrinks(
        layers_len in len_near(LAYERS_LEN),
        scratch_len in len_near(SCRATCH_LEN),
        offset in any_f32(),
        shrink_layers in len_near(LAYERS_LEN),
        shrink_scratch in len_near(SCRATCH_LEN),
        shrink_grid in 0usize..4_000_000,
        shrink_lut in len_near(DEFAULT_LUT_LEN),
        pts in prop::collection::vec(prop::array::uniform4(any_f32()), 0..20),
        parts in prop_oneof![0usize..4, Just(gridcore::MAX_PARTS + 1), any_usize()],
        extra_len in prop_oneof![0usize..8, 3 * CELLS - 1..3 * CELLS + 1],
    ) {
        let bytes: Vec<u8> = pts.iter().flatten().flat_map(|v| v.to_ne_bytes()).collect();
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        let config = MapperConfig::default().with_height_offset(offset);
        if let Ok(mut m) = GridMapper::new(vec![0.0f32; layers_len], vec![0u32; scratch_len], config) {
            let _ = m.compute_exact(&points);
            let _ = (m.layers(), m.config());
        }
        let (layers, vl) = Shrinking::new(LAYERS_LEN, 0.0f32);
        let (scratch, vs) = Shrinking::new(SCRATCH_LEN, 0u32);
        let Ok(mut m) = GridMapper::new(layers, scratch, config) else {
            prop_assert!(!offset.is_finite());
            return Ok(());
        };
        let cfg = PolarConfig::default();
        let (grid_buf, vg) = Shrinking::new(PolarGrid::<Vec<f32>>::required_len(cfg).unwrap(), 0.0f32);
        let mut grid = PolarGrid::new(grid_buf, cfg).unwrap();
        let (lut, vlut) = shared_lut();
        let lut = lut.lock().unwrap();
        prop_assert!(m.compute_exact(&points).is_ok());
        vl.store(shrink_layers, Ordering::Relaxed);
        vs.store(shrink_scratch, Ordering::Relaxed);
        vg.store(shrink_grid, Ordering::Relaxed);
        vlut.store(shrink_lut, Ordering::Relaxed);
        let whole = shrink_layers >= LAYERS_LEN && shrink_scratch >= SCRATCH_LEN;
        prop_assert_eq!(m.compute_exact(&points).is_ok(), whole);
        let polar = m.compute_polar(&points, &lut, &mut grid);
        let polar_storage = shrink_grid >= PolarGrid::<Vec<f32>>::required_len(cfg).unwrap()
            && shrink_lut >= DEFAULT_LUT_LEN;
        prop_assert_eq!(polar.is_ok(), whole && polar_storage);
        let _ = m.compute(&points, Mode::Polar, Some((&*lut, &mut grid)));
        let _ = m.compute::<Vec<u32>, Vec<f32>>(&points, Mode::Polar, None);
        // In parts: storage of any length, any number of parts; an error unless all is there.
        let mut extra = vec![0.0f32; extra_len];
        let need = gridcore::parallel_extra_len(Mode::Exact, parts, cfg);
        let exact = m.compute_exact_parallel(&points, &mut extra, parts, &gridcore::Sequential);
        let fits = need.is_ok_and(|n| n <= extra_len) && parts >= 1;
        prop_assert_eq!(exact.is_ok(), whole && fits);
        let _ = gridcore::parallel_extra_len(Mode::Polar, parts, cfg);
        let _ = m.compute_polar_parallel(&points, &lut, &mut grid, &mut extra, parts, &gridcore::Sequential);
        let _ = (m.layers().as_slice().len(), lut.entries(), lut.config());
        vlut.store(usize::MAX, Ordering::Relaxed);
    }
}

#[test]
fn the_default_table_length_is_what_sampling_gives() {
    // DEFAULT_LUT_LEN lets `required_len` skip the sampling; a non-default configuration still
    // samples, so this one counts the default's slots the long way round.
    let (lut, _) = shared_lut();
    let lut = lut.lock().unwrap();
    assert_eq!(lut.storage_len(), DEFAULT_LUT_LEN);
    let other = PolarConfig {
        azimuth_bins: 1024,
        range_bin_m: 0.1000001,
    };
    let sampled = PolarLut::<Vec<u32>>::required_len(other).unwrap();
    assert!(sampled.abs_diff(DEFAULT_LUT_LEN) < DEFAULT_LUT_LEN / 100);
    let short = PolarLut::build(vec![0u32; DEFAULT_LUT_LEN - 1], PolarConfig::default());
    assert_eq!(short.err(), Some(Error::BufferTooShort));
}
