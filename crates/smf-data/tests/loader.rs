//! The threaded loader: same batches for any worker count, exact resume, sharding, bounded
//! prefetch, errors that name the file without hanging, and the tensor conversion.

mod common;
use smf_data::augment::AugmentConfig;
use smf_data::synthetic::{SyntheticConfig, SyntheticDataset};
use smf_data::{Batch, Dataset, Loader, LoaderConfig, Position, StereoSample};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

fn synthetic(length: usize) -> Arc<dyn Dataset> {
    let cfg = SyntheticConfig { width: 64, height: 40, min_disparity: 1.0, max_disparity: 12.0, objects: 3, slanted_fraction: 0.5, seed: 4, length, ..Default::default() };
    Arc::new(SyntheticDataset::new(cfg).unwrap())
}

fn loader_cfg(workers: usize) -> LoaderConfig {
    LoaderConfig { batch_size: 2, crop: Some([32, 48]), seed: 21, workers, prefetch: 2, ..Default::default() }
}

fn collect(l: &Loader, start: Position) -> Vec<Batch> {
    l.epoch(start).map(|b| b.unwrap()).collect()
}

#[test]
fn same_batches_for_any_worker_count_and_exact_resume() {
    let ds = synthetic(9);
    let make = |w| Loader::new(ds.clone(), loader_cfg(w), Some(AugmentConfig::default())).unwrap().with_occlusion_schedule(|step| 0.01 * step as f32);
    let reference = collect(&make(0), Position { epoch: 1, batch: 0 });
    assert_eq!(reference.len(), 4, "9 samples, batches of 2, last dropped");
    for workers in [1, 3] {
        assert_eq!(collect(&make(workers), Position { epoch: 1, batch: 0 }), reference, "{workers} workers");
    }
    let resumed = collect(&make(3), Position { epoch: 1, batch: 2 });
    assert_eq!(resumed[..], reference[2..], "starting at batch 2 gives the rest of the epoch");
    let b = &reference[1];
    assert_eq!((b.epoch, b.index, b.step, b.size, b.height, b.width), (1, 1, 5, 2, 32, 48));
    assert!((b.alpha - 0.05).abs() < 1e-6, "α comes from the schedule at step 5");
    let masked = b.occlusion.as_ref().unwrap().iter().filter(|m| **m).count() as f32 / (2.0 * 32.0 * 48.0);
    assert!((masked - 0.05).abs() < 0.02, "{masked}");
    assert!(b.aug_left.as_ref().unwrap() != &b.left);
    // another epoch, another order; another seed, another order
    let l = make(2);
    assert_ne!(l.epoch_order(0), l.epoch_order(1));
    let other = Loader::new(ds.clone(), LoaderConfig { seed: 22, ..loader_cfg(2) }, None).unwrap();
    assert_ne!(other.epoch_order(1), l.epoch_order(1));
    let plain = Loader::new(ds.clone(), LoaderConfig { shuffle: false, ..loader_cfg(2) }, None).unwrap();
    assert_eq!(plain.epoch_order(5), (0..9).collect::<Vec<_>>());
    // the stream runs epoch after epoch and positions chain
    let mut s = l.stream(Position { epoch: 0, batch: 3 });
    let last = s.next().unwrap().unwrap();
    assert_eq!(l.position_after(&last), Position { epoch: 1, batch: 0 });
    assert_eq!(s.next().unwrap().unwrap(), reference[0]);
}

#[test]
fn ranks_split_the_epoch_without_overlap() {
    let ds = synthetic(10);
    let mut seen = vec![];
    for rank in 0..3 {
        let l = Loader::new(ds.clone(), LoaderConfig { rank, world_size: 3, batch_size: 1, ..loader_cfg(1) }, None).unwrap();
        assert_eq!(l.batches_per_epoch(), 3);
        let batches = collect(&l, Position::default());
        seen.extend(batches.iter().flat_map(|b| b.samples.clone()));
    }
    let mut uniq = seen.clone();
    uniq.sort();
    uniq.dedup();
    assert_eq!((seen.len(), uniq.len()), (9, 9), "9 of 10 samples, each once");
    assert!(Loader::new(ds.clone(), LoaderConfig { rank: 3, world_size: 3, ..loader_cfg(1) }, None).is_err());
}

/// Counts `get` calls; panics on one index.
struct Counting {
    inner: Arc<dyn Dataset>,
    calls: AtomicUsize,
    panic_on: Option<usize>,
}

impl Dataset for Counting {
    fn len(&self) -> usize {
        self.inner.len()
    }
    fn get(&self, index: usize) -> smf_core::Result<StereoSample> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        assert!(Some(index) != self.panic_on, "simulated decoder crash on {index}");
        self.inner.get(index)
    }
    fn name(&self) -> &str {
        "counting"
    }
}

#[test]
fn prefetch_is_bounded_and_a_panic_is_an_error_not_a_hang() {
    let counting = Arc::new(Counting { inner: synthetic(20), calls: AtomicUsize::new(0), panic_on: None });
    let cfg = LoaderConfig { batch_size: 2, prefetch: 3, workers: 2, shuffle: false, ..loader_cfg(2) };
    let l = Loader::new(counting.clone(), cfg.clone(), None).unwrap();
    let mut it = l.epoch(Position::default());
    for consumed in 1..=3 {
        it.next().unwrap().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let calls = counting.calls.load(Ordering::SeqCst);
        assert!(calls <= (consumed + 3) * 2, "{calls} samples loaded after {consumed} batches with prefetch 3");
    }
    drop(it);

    let crashing = Arc::new(Counting { inner: synthetic(8), calls: AtomicUsize::new(0), panic_on: Some(3) });
    let l = Loader::new(crashing, LoaderConfig { shuffle: false, ..cfg }, None).unwrap();
    let results: Vec<_> = l.epoch(Position::default()).collect();
    assert_eq!(results.len(), 4, "the epoch still ends");
    let err = results[1].as_ref().unwrap_err().to_string();
    assert!(err.contains("panicked") && err.contains("batch 1"), "{err}");
    assert!(results[0].is_ok() && results[2].is_ok() && results[3].is_ok());
}

#[test]
fn a_corrupt_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    for n in 0..4 {
        for side in ["left", "right"] {
            common::write_rgb(&dir.path().join(format!("{side}/{n}.png")), 50, 30, |x, y, c| ((x + y + c + n) % 9) as f32 / 8.0);
        }
    }
    std::fs::write(dir.path().join("right/2.png"), b"\x89PNG truncated").unwrap();
    let ds = Arc::new(smf_data::folder::open(dir.path()).unwrap());
    for workers in [0, 2] {
        let l = Loader::new(ds.clone(), LoaderConfig { batch_size: 1, crop: Some([24, 40]), shuffle: false, workers, ..Default::default() }, Some(AugmentConfig::default())).unwrap();
        let results: Vec<_> = l.epoch(Position::default()).collect();
        assert_eq!(results.len(), 4);
        let err = results[2].as_ref().unwrap_err().to_string();
        assert!(err.contains("right/2.png"), "{err}");
        let ok = results[3].as_ref().unwrap();
        assert!(ok.disparity.is_none() && ok.aug_right.is_some());
    }
}

#[test]
fn tensors_match_the_buffers() {
    let l = Loader::new(synthetic(4), loader_cfg(1), Some(AugmentConfig::default())).unwrap();
    let b = l.epoch(Position::default()).next().unwrap().unwrap();
    let t = b.to_tensors(tch::Device::Cpu).unwrap();
    assert_eq!(t.left.size(), [2, 3, 32, 48]);
    assert_eq!(t.disparity.as_ref().unwrap().size(), [2, 1, 32, 48]);
    assert_eq!(Vec::<f32>::try_from(t.left.flatten(0, -1)).unwrap(), b.left);
    assert_eq!(Vec::<f32>::try_from(t.aug_right.as_ref().unwrap().flatten(0, -1)).unwrap(), *b.aug_right.as_ref().unwrap());
    assert_eq!(Vec::<f32>::try_from(t.disparity.as_ref().unwrap().flatten(0, -1)).unwrap(), *b.disparity.as_ref().unwrap());
    let occ: Vec<f32> = Vec::try_from(t.occlusion.as_ref().unwrap().flatten(0, -1)).unwrap();
    assert!(occ.iter().zip(b.occlusion.as_ref().unwrap()).all(|(f, m)| *f == if *m { 1.0 } else { 0.0 }));
    assert_eq!(t.valid.as_ref().unwrap().sum(tch::Kind::Float).double_value(&[]), 2.0 * 32.0 * 48.0);
    assert!(t.nonocc.is_some());
    // images of different sizes without a crop: a clear error, not a panic
    let dir = tempfile::tempdir().unwrap();
    for (n, w) in [(0, 40), (1, 44)] {
        for side in ["left", "right"] {
            common::write_rgb(&dir.path().join(format!("{side}/{n}.png")), w, 20, |_, _, _| 0.5);
        }
    }
    let ds = Arc::new(smf_data::folder::open(dir.path()).unwrap());
    let l = Loader::new(ds, LoaderConfig { batch_size: 2, shuffle: false, ..Default::default() }, None).unwrap();
    let err = l.epoch(Position::default()).next().unwrap().unwrap_err().to_string();
    assert!(err.contains("set a crop size"), "{err}");
}

/// A weighted concat (§4.1 data mixing): each epoch draws the parts by their weights through
/// every rank, a part drawn less than its size sees other samples next epoch, one drawn more
/// repeats samples with their own crops, and without weights nothing changes (each sample once).
#[test]
fn weighted_concat_draws_parts_by_weight_and_repeats_get_their_own_crops() {
    use smf_data::ConcatDataset;
    let (big, small) = (synthetic(12), {
        let cfg = SyntheticConfig { width: 64, height: 40, min_disparity: 1.0, max_disparity: 12.0, objects: 3, slanted_fraction: 0.5, seed: 8, length: 4, ..Default::default() };
        Arc::new(SyntheticDataset::new(cfg).unwrap()) as Arc<dyn Dataset>
    });
    let plain = Arc::new(ConcatDataset::new(vec![big.clone(), small.clone()]));
    let l = Loader::new(plain, LoaderConfig { batch_size: 1, ..loader_cfg(0) }, None).unwrap();
    let mut order = l.epoch_order(0);
    order.sort();
    assert_eq!(order, (0..16).collect::<Vec<_>>(), "unweighted: each sample once");

    // 1:1 over 16 draws: 8 of the 12 big samples, 8 draws of the 4 small ones (each twice)
    let weighted = Arc::new(ConcatDataset::weighted(vec![big, small], vec![1.0, 1.0], "data.weights").unwrap());
    assert_eq!(weighted.quotas(), vec![8, 8]);
    let mut seen = vec![];
    for rank in 0..2 {
        let l = Loader::new(weighted.clone(), LoaderConfig { batch_size: 1, rank, world_size: 2, ..loader_cfg(0) }, None).unwrap();
        let batches = collect(&l, Position::default());
        seen.extend(batches.iter().map(|b| (b.samples[0], b.crops[0])));
    }
    assert_eq!(seen.len(), 16);
    assert_eq!(seen.iter().filter(|(i, _)| *i >= 12).count(), 8);
    for i in 12..16 {
        let crops: Vec<_> = seen.iter().filter(|(j, _)| *j == i).map(|(_, c)| *c).collect();
        assert_eq!(crops.len(), 2, "sample {i} twice");
        assert_ne!(crops[0], crops[1], "sample {i}: a repeat is cropped anew");
    }
    let big_in = |epoch| {
        let mut v: Vec<usize> = weighted.epoch_indices(epoch, 21).into_iter().filter(|i| *i < 12).collect();
        v.sort();
        v
    };
    assert_eq!(big_in(0).len(), 8);
    assert_ne!(big_in(0), big_in(1), "the under-drawn part shows another subset next epoch");
    assert!(ConcatDataset::weighted(vec![synthetic(3)], vec![-1.0], "finetune.data.weights").err().unwrap().to_string().contains("finetune.data.weights"));
}
