//! A whole-dataset scan for people: counts, label statistics, modalities present and
//! every bad file with its reason (what `gtpcl dataset inspect` prints).

use crate::error::{DataError, Result};
use crate::formats::{BadSamples, Dataset, Labels, LoadOptions};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// How many samples have each kind of file.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Modalities {
    /// RGB images.
    pub rgb: usize,
    /// Depth images.
    pub depth: usize,
    /// Point clouds (Cornell).
    pub point_cloud: usize,
    /// Label files.
    pub labels: usize,
    /// Masks.
    pub mask: usize,
    /// Synthetic scene descriptions.
    pub scene: usize,
}

/// What a scan of a dataset found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InspectReport {
    /// The folder.
    pub root: String,
    /// Its layout.
    pub format: String,
    /// Images found.
    pub images: usize,
    /// Distinct object ids (0 when the layout has none).
    pub objects: usize,
    /// Files present.
    pub modalities: Modalities,
    /// Image sizes (`W×H` → count) of the samples that loaded.
    pub sizes: BTreeMap<String, usize>,
    /// Images that loaded with at least one rectangle.
    pub labelled_images: usize,
    /// Rectangles kept over all images.
    pub rectangles: usize,
    /// Fewest rectangles on a labelled image.
    pub rects_min: usize,
    /// Mean rectangles per labelled image.
    pub rects_mean: f64,
    /// Most rectangles on an image.
    pub rects_max: usize,
    /// Rectangles dropped (NaN rows, outside the image), with `file:line: reason` for the
    /// first 20.
    pub dropped: usize,
    /// The first dropped rectangles.
    pub dropped_examples: Vec<String>,
    /// Smallest and largest valid depth in metres, over samples with depth.
    pub depth_range: Option<(f32, f32)>,
    /// Share of depth pixels that were holes, before inpainting.
    pub depth_hole_fraction: Option<f64>,
    /// Samples that failed to load, with the error.
    pub bad: Vec<(String, String)>,
}

/// Loads every sample of `ds` (each with what it has), gathering the report. With
/// [`BadSamples::Stop`] the first bad sample ends the scan with its error.
/// `progress(done, total)` is called after each sample.
pub fn inspect(
    ds: &Dataset,
    policy: BadSamples,
    mut progress: impl FnMut(usize, usize),
) -> Result<InspectReport> {
    let mut m = Modalities::default();
    for s in &ds.samples {
        m.rgb += s.rgb.is_some() as usize;
        m.depth += s.depth.is_some() as usize;
        m.point_cloud += s.point_cloud.is_some() as usize;
        m.labels += s.labels.is_some() as usize;
        m.mask += s.mask.is_some() as usize;
        m.scene += s.scene.is_some() as usize;
    }
    let objects: BTreeSet<&str> = ds.samples.iter().filter_map(|s| s.object_id.as_deref()).collect();
    let mut r = InspectReport {
        root: ds.root.display().to_string(),
        format: ds.format.name().into(),
        images: ds.samples.len(),
        objects: objects.len(),
        modalities: m,
        sizes: BTreeMap::new(),
        labelled_images: 0,
        rectangles: 0,
        rects_min: usize::MAX,
        rects_mean: 0.0,
        rects_max: 0,
        dropped: 0,
        dropped_examples: Vec::new(),
        depth_range: None,
        depth_hole_fraction: None,
        bad: Vec::new(),
    };
    let (mut holes, mut depth_px) = (0usize, 0usize);
    for (i, sr) in ds.samples.iter().enumerate() {
        let opts = LoadOptions {
            rgb: sr.rgb.is_some(),
            depth: sr.depth.is_some() || sr.point_cloud.is_some(),
            mask: false,
            labels: Labels::Optional,
        };
        let res = ds.load(i, &opts).and_then(|s| match (&sr.labels, s.rects.is_empty()) {
            (Some(p), true) => Err(DataError::NoLabels { path: p.clone(), dropped: s.dropped.len() }),
            _ => Ok(s),
        });
        match res {
            Ok(s) => {
                if let Some((w, h)) = s.size() {
                    *r.sizes.entry(format!("{w}×{h}")).or_default() += 1;
                }
                if !s.rects.is_empty() {
                    r.labelled_images += 1;
                    r.rectangles += s.rects.len();
                    r.rects_min = r.rects_min.min(s.rects.len());
                    r.rects_max = r.rects_max.max(s.rects.len());
                }
                r.dropped += s.dropped.len();
                for d in s.dropped.iter().take(20usize.saturating_sub(r.dropped_examples.len())) {
                    r.dropped_examples.push(format!("{}:{}: {}", d.path.display(), d.line, d.reason));
                }
                if let Some(d) = &s.depth {
                    holes += d.holes();
                    depth_px += d.data.len();
                    if let Some((lo, hi)) = d.range() {
                        r.depth_range = Some(match r.depth_range {
                            Some((a, b)) => (a.min(lo), b.max(hi)),
                            None => (lo, hi),
                        });
                    }
                }
            }
            Err(e) if policy == BadSamples::Skip => r.bad.push((sr.id.clone(), e.to_string())),
            Err(e) => return Err(e),
        }
        progress(i + 1, ds.samples.len());
    }
    if r.labelled_images == 0 {
        r.rects_min = 0;
    } else {
        r.rects_mean = r.rectangles as f64 / r.labelled_images as f64;
    }
    if depth_px > 0 {
        r.depth_hole_fraction = Some(holes as f64 / depth_px as f64);
    }
    Ok(r)
}
