//! Batches made by worker threads, delivered in order. Each example's randomness is keyed
//! by (seed, epoch, image id) in `gtpcl_data::pipeline`, and the epoch's order by (seed,
//! epoch), so the batches are the same whatever the number of workers or their timing.
//! Workers run at most `prefetch` batches ahead of the consumer.

use crate::error::Result;
use gtpcl_data::pipeline::{make_example, PipelineConfig};
use gtpcl_data::sparse::keyed_seed;
use gtpcl_data::transform::View;
use gtpcl_data::Dataset;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// One batch in plain memory (tensors are made by the consumer).
#[derive(Debug)]
pub struct BatchData {
    /// Index of the batch in the epoch.
    pub index: usize,
    /// Image ids.
    pub ids: Vec<String>,
    /// Inputs, `B × C × S × S` row-major.
    pub input: Vec<f32>,
    /// Targets quality, cos, sin, width, each `B × S × S`.
    pub targets: [Vec<f32>; 4],
    /// The views (all rectangles, the source → view map).
    pub views: Vec<View>,
    /// Batch size.
    pub len: usize,
}

/// The training order of epoch `epoch`: positions `0..n` shuffled by (seed, epoch).
pub fn epoch_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(keyed_seed(seed, &format!("order#{epoch}"))));
    order
}

/// Cuts `order` into batches of `size`; `drop_last` drops an incomplete tail, unless it
/// is the only batch.
pub fn batches(order: &[usize], size: usize, drop_last: bool) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = order.chunks(size).map(|c| c.to_vec()).collect();
    if drop_last && out.len() > 1 && out.last().is_some_and(|b| b.len() < size) {
        out.pop();
    }
    out
}

/// Makes one batch of dataset indices.
pub fn make_batch(
    ds: &Dataset,
    index: usize,
    items: &[usize],
    cfg: &PipelineConfig,
    epoch: u64,
    training: bool,
) -> Result<BatchData> {
    let mut b = BatchData {
        index,
        ids: Vec::with_capacity(items.len()),
        input: Vec::new(),
        targets: Default::default(),
        views: Vec::with_capacity(items.len()),
        len: items.len(),
    };
    for &i in items {
        let ex = make_example(ds, i, cfg, epoch, training)?;
        b.ids.push(ex.id);
        b.input.extend_from_slice(&ex.input);
        for (dst, src) in b.targets.iter_mut().zip([
            &ex.targets.quality,
            &ex.targets.cos,
            &ex.targets.sin,
            &ex.targets.width,
        ]) {
            dst.extend_from_slice(src);
        }
        b.views.push(ex.view);
    }
    Ok(b)
}

struct Gate {
    consumed: Mutex<usize>,
    cv: Condvar,
    stop: AtomicBool,
}

/// Makes batch `k` from its list of dataset positions.
pub type MakeBatch<T> = dyn Fn(usize, &[usize]) -> Result<T> + Send + Sync;

/// An ordered stream of batches made by worker threads.
pub struct Loader<T = BatchData> {
    rx: Option<Receiver<(usize, Result<T>)>>,
    pending: BTreeMap<usize, Result<T>>,
    next: usize,
    total: usize,
    gate: Arc<Gate>,
    workers: Vec<JoinHandle<()>>,
}

impl Loader<BatchData> {
    /// Starts `workers` threads making training or validation `batches` (lists of
    /// dataset indices) of `ds` in order.
    pub fn spawn(
        ds: Arc<Dataset>,
        batches: Vec<Vec<usize>>,
        cfg: PipelineConfig,
        epoch: u64,
        training: bool,
        workers: usize,
        prefetch: usize,
    ) -> Self {
        let make = move |k: usize, items: &[usize]| make_batch(&ds, k, items, &cfg, epoch, training);
        Loader::with(batches, workers, prefetch, Arc::new(make))
    }
}

impl<T: Send + 'static> Loader<T> {
    /// Starts `workers` threads running `make` on `batches` in order.
    pub fn with(batches: Vec<Vec<usize>>, workers: usize, prefetch: usize, make: Arc<MakeBatch<T>>) -> Self {
        let total = batches.len();
        let batches = Arc::new(batches);
        let gate =
            Arc::new(Gate { consumed: Mutex::new(0), cv: Condvar::new(), stop: AtomicBool::new(false) });
        let claim = Arc::new(Mutex::new(0usize));
        let (tx, rx) = sync_channel(prefetch.max(1) + workers);
        let handles = (0..workers.max(1))
            .map(|_| {
                let (batches, gate, claim, tx, make) =
                    (batches.clone(), gate.clone(), claim.clone(), tx.clone(), make.clone());
                std::thread::spawn(move || loop {
                    let k = {
                        let mut c = claim.lock().expect("loader lock");
                        let k = *c;
                        *c += 1;
                        k
                    };
                    if k >= batches.len() {
                        return;
                    }
                    {
                        let mut consumed = gate.consumed.lock().expect("loader lock");
                        while k >= *consumed + prefetch.max(1) && !gate.stop.load(Ordering::Relaxed) {
                            consumed = gate.cv.wait(consumed).expect("loader lock");
                        }
                    }
                    if gate.stop.load(Ordering::Relaxed) {
                        return;
                    }
                    if tx.send((k, make(k, &batches[k]))).is_err() {
                        return;
                    }
                })
            })
            .collect();
        Loader { rx: Some(rx), pending: BTreeMap::new(), next: 0, total, gate, workers: handles }
    }

    /// Number of batches in all.
    pub fn len(&self) -> usize {
        self.total
    }

    /// True when there are no batches.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }
}

impl<T> Iterator for Loader<T> {
    type Item = Result<T>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.next >= self.total {
            return None;
        }
        let rx = self.rx.as_ref()?;
        while !self.pending.contains_key(&self.next) {
            match rx.recv() {
                Ok((k, b)) => {
                    self.pending.insert(k, b);
                }
                Err(_) => return None,
            }
        }
        let b = self.pending.remove(&self.next);
        self.next += 1;
        *self.gate.consumed.lock().expect("loader lock") = self.next;
        self.gate.cv.notify_all();
        b
    }
}

impl<T> Drop for Loader<T> {
    fn drop(&mut self) {
        self.gate.stop.store(true, Ordering::Relaxed);
        self.gate.cv.notify_all();
        self.rx = None;
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_are_permutations_keyed_by_epoch() {
        let a = epoch_order(50, 1, 0);
        let mut s = a.clone();
        s.sort();
        assert_eq!(s, (0..50).collect::<Vec<_>>());
        assert_eq!(a, epoch_order(50, 1, 0));
        assert_ne!(a, epoch_order(50, 1, 1));
        assert_ne!(a, epoch_order(50, 2, 0));
    }

    #[test]
    fn batches_drop_only_an_incomplete_tail() {
        let o: Vec<usize> = (0..10).collect();
        assert_eq!(batches(&o, 4, true).len(), 2);
        assert_eq!(batches(&o, 4, false).len(), 3);
        assert_eq!(batches(&o[..3], 4, true), vec![vec![0, 1, 2]]);
    }
}
