//! A bounded in-memory cache of decoded samples, so that the epochs after the first do
//! not decode the same PNG and TIFF files again (on 2 cores, decoding competes with the
//! network for the CPU every epoch). Samples are kept at their source resolution, so a
//! cached sample is the very sample a fresh load gives and the numbers do not change.
//! The cache holds what fits in its byte budget, first come first kept (no eviction: in
//! a shuffled epoch every sample is as likely next, and a cache that evicts would
//! thrash); the rest is decoded each time. A clone of the dataset shares the cache.

use super::LoadOptions;
use crate::sample::Sample;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Shared, bounded cache of decoded samples keyed by (sample index, what was decoded).
#[derive(Clone, Default)]
pub struct SampleCache {
    inner: Arc<Mutex<Inner>>,
}

#[derive(Default)]
struct Inner {
    budget: usize,
    used: usize,
    map: HashMap<(usize, LoadOptions), Arc<Sample>>,
    hits: u64,
    misses: u64,
}

/// Counts of a cache.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CacheStats {
    /// Samples held.
    pub samples: usize,
    /// Bytes held.
    pub bytes: usize,
    /// Byte budget.
    pub budget: usize,
    /// Loads served from memory.
    pub hits: u64,
    /// Loads that decoded files.
    pub misses: u64,
}

impl std::fmt::Debug for SampleCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SampleCache({:?})", self.stats())
    }
}

/// Two datasets compare equal whatever their caches hold.
impl PartialEq for SampleCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Bytes a decoded sample occupies.
pub fn sample_bytes(s: &Sample) -> usize {
    s.rgb.as_ref().map_or(0, |i| i.data.len())
        + s.depth.as_ref().map_or(0, |d| 4 * d.data.len())
        + s.mask.as_ref().map_or(0, |m| m.data.len())
        + s.rects.len() * std::mem::size_of::<gtpcl_grasp::GraspRect>()
        + 256
}

impl SampleCache {
    /// A cache that holds at most `budget` bytes (0: caches nothing).
    pub fn new(budget: usize) -> Self {
        SampleCache { inner: Arc::new(Mutex::new(Inner { budget, ..Default::default() })) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A worker that panicked while holding the lock left the map consistent (every
        // write is one insert): keep using it.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The cached sample, or `load()`'s, kept when it fits the budget.
    pub fn get_or_load<E>(
        &self,
        index: usize,
        opts: &LoadOptions,
        load: impl FnOnce() -> Result<Sample, E>,
    ) -> Result<Sample, E> {
        if let Some(s) = {
            let mut g = self.lock();
            let hit = g.map.get(&(index, *opts)).cloned();
            if hit.is_some() {
                g.hits += 1;
            } else {
                g.misses += 1;
            }
            hit
        } {
            return Ok((*s).clone());
        }
        let s = load()?; // decoded outside the lock: workers decode in parallel
        let bytes = sample_bytes(&s);
        let mut g = self.lock();
        if g.used + bytes <= g.budget && !g.map.contains_key(&(index, *opts)) {
            g.used += bytes;
            g.map.insert((index, *opts), Arc::new(s.clone()));
        }
        Ok(s)
    }

    /// What the cache holds and how often it served.
    pub fn stats(&self) -> CacheStats {
        let g = self.lock();
        CacheStats { samples: g.map.len(), bytes: g.used, budget: g.budget, hits: g.hits, misses: g.misses }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::Labels;
    use crate::Format;

    fn sample(id: &str, px: usize) -> Sample {
        Sample {
            id: id.into(),
            object_id: None,
            format: Format::Jacquard,
            rgb: Some(crate::image::RgbImage { width: px, height: 1, data: vec![7; 3 * px] }),
            depth: None,
            mask: None,
            rects: Vec::new(),
            dropped: Vec::new(),
        }
    }

    #[test]
    fn serves_the_same_sample_and_keeps_within_budget() {
        let opts = LoadOptions { rgb: true, depth: false, mask: false, labels: Labels::Required };
        let c = SampleCache::new(2 * sample_bytes(&sample("a", 100)));
        let mut decodes = 0;
        for round in 0..3 {
            for i in 0..3 {
                let s = c
                    .get_or_load(i, &opts, || {
                        decodes += 1;
                        Ok::<_, ()>(sample(&format!("s{i}"), 100))
                    })
                    .unwrap();
                assert_eq!(s, sample(&format!("s{i}"), 100), "round {round}");
            }
        }
        // Two fit; the third is decoded every time.
        assert_eq!(decodes, 3 + 1 + 1);
        let st = c.stats();
        assert_eq!((st.samples, st.hits, st.misses), (2, 4, 5));
        assert!(st.bytes <= st.budget);
        // Other options are another entry; an error is passed through and not kept.
        let depth = LoadOptions { depth: true, ..opts };
        assert!(c.get_or_load(0, &depth, || Err::<Sample, _>("bad file")).is_err());
        assert_eq!(c.stats().samples, 2);
    }
}
