//! Dataset layouts: scanning a folder into [`SampleRef`]s and loading them into
//! [`Sample`]s (SPEC §2). One submodule per format holds its label parser.

pub mod cache;
pub mod cbrgd;
pub mod cornell;
pub mod ivalab;
pub mod jacquard;
pub mod regrad;

use crate::error::{DataError, Result};
use crate::image::DepthImage;
use crate::io;
use crate::sample::{Dropped, Format, JacquardDepth, Sample, SampleRef};
use gtpcl_grasp::GraspRect;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a label parser returns: each rectangle with its 1-based line (JSON: entry),
/// and the rectangles it dropped.
pub type ParsedLabels = (Vec<(usize, GraspRect)>, Vec<Dropped>);

/// Samples that loaded, and the ids of those that did not with their errors.
pub type LoadedSamples = (Vec<Sample>, Vec<(String, DataError)>);

/// A scanned dataset: its root, layout and samples (sorted by id).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The folder scanned.
    pub root: PathBuf,
    /// The layout.
    pub format: Format,
    /// Samples sorted by id.
    pub samples: Vec<SampleRef>,
    /// Decoded samples kept in memory (none unless [`Dataset::with_cache`]).
    pub cache: Option<cache::SampleCache>,
    /// The REGRAD reader's settings (used when loading labels).
    pub regrad: regrad::RegradOptions,
    /// Rectangles added to a training image's kept labels, by image id, in source pixels:
    /// pseudo-labels of self-training. Training examples only; validation, scoring and
    /// pictures use the image's own labels.
    pub extra_labels: std::collections::BTreeMap<String, Vec<GraspRect>>,
}

/// Options of a scan.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScanOptions {
    /// Force a layout instead of detecting it.
    pub format: Option<Format>,
    /// Which Jacquard depth to use.
    pub jacquard_depth: JacquardDepth,
    /// REGRAD: where the grasp part lies and which rectangles to keep.
    pub regrad: regrad::RegradOptions,
}

/// Whether a sample without labels is an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Labels {
    /// A missing or empty label file is an error (training, evaluation).
    #[default]
    Required,
    /// Labels are read when present (inspection, rendering).
    Optional,
    /// Labels are not read (contrastive pre-training on unlabelled images).
    Ignore,
}

/// What to decode of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct LoadOptions {
    /// Decode RGB (a missing RGB file is then an error).
    pub rgb: bool,
    /// Decode depth (a missing depth source is then an error).
    pub depth: bool,
    /// Decode the mask when present.
    pub mask: bool,
    /// Label policy.
    pub labels: Labels,
}

impl LoadOptions {
    /// The channels `modality` uses, no mask, labels by `labels`.
    pub fn for_modality(modality: crate::Modality, labels: Labels) -> Self {
        LoadOptions { rgb: modality.uses_rgb(), depth: modality.uses_depth(), mask: false, labels }
    }
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { rgb: true, depth: true, mask: false, labels: Labels::Required }
    }
}

/// What to do with a sample that fails to load during a whole-dataset pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum BadSamples {
    /// Report it and go on.
    #[default]
    Skip,
    /// Stop at the first one with its error.
    Stop,
}

impl Dataset {
    /// Scans `root`, detecting its layout unless `opts.format` names one.
    pub fn open(root: &Path, opts: ScanOptions) -> Result<Dataset> {
        if !root.is_dir() {
            return Err(DataError::Missing { path: root.to_path_buf(), what: "dataset folder" });
        }
        opts.regrad.validate()?;
        let format = match opts.format {
            Some(f) => f,
            None => detect(root)?,
        };
        let mut samples = match format {
            Format::Cornell => cornell::scan(root)?,
            Format::Jacquard => jacquard::scan(root, opts.jacquard_depth)?,
            Format::Ivalab => ivalab::scan(root)?,
            Format::Regrad => regrad::scan(root, &opts.regrad)?,
            Format::Cbrgd => cbrgd::scan(root)?,
        };
        if samples.is_empty() {
            return Err(DataError::Layout {
                path: root.to_path_buf(),
                msg: format!("no {} samples found", format.name()),
            });
        }
        samples.sort_by(|a, b| a.id.cmp(&b.id));
        for w in samples.windows(2) {
            if w[0].id == w[1].id {
                return Err(DataError::Layout {
                    path: root.to_path_buf(),
                    msg: format!("two samples share the id `{}`", w[0].id),
                });
            }
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            format,
            samples,
            cache: None,
            regrad: opts.regrad,
            extra_labels: Default::default(),
        })
    }

    /// The same dataset with a cache of decoded samples of at most `budget` bytes.
    pub fn with_cache(mut self, budget: usize) -> Self {
        self.cache = (budget > 0).then(|| cache::SampleCache::new(budget));
        self
    }

    /// Loads sample `i` (from the cache when it holds it).
    pub fn load(&self, i: usize, opts: &LoadOptions) -> Result<Sample> {
        match &self.cache {
            Some(c) => c.get_or_load(i, opts, || load_sample(&self.samples[i], opts, &self.regrad)),
            None => load_sample(&self.samples[i], opts, &self.regrad),
        }
    }

    /// The (image id, object id) pairs a split is made of: every sample but REGRAD views
    /// without a grasp file (normal in that release, so left out rather than reported).
    pub fn split_items(&self) -> Vec<(String, Option<String>)> {
        self.samples
            .iter()
            .filter(|s| s.format != Format::Regrad || s.labels.is_some())
            .map(|s| (s.id.clone(), s.object_id.clone()))
            .collect()
    }

    /// Index of the sample with this id.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.samples.binary_search_by(|s| s.id.as_str().cmp(id)).ok()
    }

    /// Loads every sample; bad ones are skipped (and returned beside) or stop the pass.
    /// `progress(done, total)` is called after each sample.
    pub fn load_all(
        &self,
        opts: &LoadOptions,
        policy: BadSamples,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<LoadedSamples> {
        let mut good = Vec::new();
        let mut bad = Vec::new();
        for i in 0..self.samples.len() {
            match self.load(i, opts) {
                Ok(s) => good.push(s),
                Err(e) if policy == BadSamples::Skip => bad.push((self.samples[i].id.clone(), e)),
                Err(e) => return Err(e),
            }
            progress(i + 1, self.samples.len());
        }
        Ok((good, bad))
    }
}

/// Guesses the layout of a folder from the files in it.
pub fn detect(root: &Path) -> Result<Format> {
    if root.join("images").is_dir() && root.join("annotations").is_dir() {
        return Ok(Format::Ivalab);
    }
    if regrad::is_view(root) {
        return Ok(Format::Regrad);
    }
    let mut found = None;
    walk(root, 3, &mut |p| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if found.is_none() {
            if cornell::parse_rgb_name(name).is_some() {
                found = Some(Format::Cornell);
            } else if name.ends_with("_RGB.png") {
                found = Some(Format::Jacquard);
            } else if name == "camera_info.json" && p.parent().is_some_and(regrad::is_view) {
                found = Some(Format::Regrad);
            } else if cbrgd::parse_label_name(name).is_some() {
                found = Some(Format::Cbrgd);
            }
        }
    })?;
    found.ok_or_else(|| DataError::Layout {
        path: root.to_path_buf(),
        msg: "not a Cornell, Jacquard, ivalab, REGRAD or CBRGD folder (no pcdNNNNr.png, *_RGB.png, \
              images/+annotations/, <view>/camera_info.json or NNNNcpos.txt found)"
            .into(),
    })
}

/// Calls `f` on every file under `dir`, at most `depth` folders down, in sorted order.
pub(crate) fn walk(dir: &Path, depth: usize, f: &mut dyn FnMut(&Path)) -> Result<()> {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DataError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if depth > 0 {
                walk(&p, depth - 1, f)?;
            }
        } else {
            f(&p);
        }
    }
    Ok(())
}

/// Loads the files of one sample (`regrad`: the REGRAD reader's settings).
pub fn load_sample(r: &SampleRef, opts: &LoadOptions, regrad: &regrad::RegradOptions) -> Result<Sample> {
    let main = r.rgb.clone().or_else(|| r.depth.clone()).unwrap_or_else(|| PathBuf::from(&r.id));
    let rgb = if opts.rgb {
        let p = r.rgb.as_ref().ok_or_else(|| DataError::Missing { path: main.clone(), what: "RGB image" })?;
        Some(io::load_rgb(p)?)
    } else {
        None
    };
    let depth = if opts.depth { Some(load_depth(r, &main)?) } else { None };
    if let (Some(i), Some(d), Some(p)) = (&rgb, &depth, r.depth.as_ref().or(r.point_cloud.as_ref())) {
        if (i.width, i.height) != (d.width, d.height) {
            return Err(DataError::Mismatch {
                path: p.clone(),
                msg: format!(
                    "depth is {}×{} but the RGB image is {}×{}",
                    d.width, d.height, i.width, i.height
                ),
            });
        }
    }
    let mask = match (&r.mask, opts.mask) {
        (Some(p), true) => Some(io::load_gray_png(p)?),
        _ => None,
    };
    let mut sample = Sample {
        id: r.id.clone(),
        object_id: r.object_id.clone(),
        format: r.format,
        rgb,
        depth,
        mask,
        rects: Vec::new(),
        dropped: Vec::new(),
    };
    if opts.labels == Labels::Ignore {
        return Ok(sample);
    }
    let Some(lp) = &r.labels else {
        if opts.labels == Labels::Required {
            return Err(DataError::Missing { path: label_path_guess(r, &main), what: "grasp label file" });
        }
        return Ok(sample);
    };
    let text = io::read_text(lp)?;
    let (rects, mut dropped) = match r.format {
        Format::Cornell | Format::Cbrgd => cornell::parse_cpos(lp, &text)?,
        Format::Jacquard => jacquard::parse_grasps(lp, &text)?,
        Format::Ivalab => ivalab::parse_annotations(lp, &text)?,
        Format::Regrad => {
            // The opening side is decided with the view's depth, loaded for it when the
            // channels asked for leave it out (labels must not depend on the modality).
            let own;
            let depth = match (&sample.depth, &r.depth) {
                (Some(d), _) => Some(d),
                (None, Some(_)) => {
                    own = load_depth(r, &main)?;
                    Some(&own)
                }
                (None, None) => None,
            };
            regrad::load_grasps(r, lp, &text, depth, regrad)?
        }
    };
    let (kept, out) = drop_outside(lp, rects, sample.size());
    dropped.extend(out);
    if kept.is_empty() && opts.labels == Labels::Required {
        return Err(DataError::NoLabels { path: lp.clone(), dropped: dropped.len() });
    }
    sample.rects = kept.into_iter().map(|(_, r)| r).collect();
    sample.dropped = dropped;
    Ok(sample)
}

fn label_path_guess(r: &SampleRef, main: &Path) -> PathBuf {
    let stem = main.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let name = match r.format {
        Format::Cornell => stem.replacen("r.png", "cpos.txt", 1),
        Format::Jacquard => stem.replacen("_RGB.png", "_grasps.txt", 1),
        Format::Ivalab => {
            // images/NAME.png → annotations/NAME.txt
            let name = format!("{}.txt", stem.strip_suffix(".png").unwrap_or(stem));
            let dir = main.parent().and_then(Path::parent).unwrap_or(Path::new(""));
            return dir.join("annotations").join(name);
        }
        Format::Regrad => {
            // <split>/<scene>/<view>/rgb.jpg → <split>/<scene>/<view>.json
            let view = main.parent().unwrap_or(Path::new(""));
            let name = view.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            return view.with_file_name(format!("{name}.json"));
        }
        Format::Cbrgd => stem.replacen(".png", "cpos.txt", 1),
    };
    main.with_file_name(name)
}

/// Rectangles whose centre lies outside the image, or whose opening or jaw is longer
/// than twice the image's diagonal, are dropped and reported.
fn drop_outside(
    path: &Path,
    rects: Vec<(usize, GraspRect)>,
    size: Option<(usize, usize)>,
) -> (Vec<(usize, GraspRect)>, Vec<Dropped>) {
    let Some((w, h)) = size else {
        return (rects, Vec::new());
    };
    let mut dropped = Vec::new();
    let kept = rects
        .into_iter()
        .filter(|(line, r)| {
            let [x, y] = r.center();
            let inside = x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64;
            let longest = 2.0 * (w as f64).hypot(h as f64);
            let side = r.opening().max(r.jaw());
            let reason = if !inside {
                format!("centre ({x:.1}, {y:.1}) is outside the {w}×{h} image")
            } else if side > longest {
                format!("a side of {side:.1} px is longer than twice the image's diagonal")
            } else {
                return true;
            };
            dropped.push(Dropped { path: path.to_path_buf(), line: *line, reason });
            false
        })
        .collect();
    (kept, dropped)
}

/// A sample's depth; one without a single valid pixel is an error (it would be
/// inpainted into a flat, made-up surface).
fn load_depth(r: &SampleRef, main: &Path) -> Result<DepthImage> {
    let (p, d) = if let Some(p) = &r.depth {
        let is_png = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
        (p, if is_png { io::load_depth_png_mm(p, 1e-3)? } else { io::load_depth_tiff(p)? })
    } else if let Some(p) = &r.point_cloud {
        let text = io::read_text(p)?;
        let (w, h) = cornell::FRAME_SIZE;
        (p, cornell::depth_from_pcd(p, &text, w, h)?)
    } else {
        return Err(DataError::Missing {
            path: main.to_path_buf(),
            what: "depth image (no depth TIFF or point cloud)",
        });
    };
    io::check_some_depth(p, &d)?;
    Ok(d)
}

/// The non-blank lines of a text file, trimmed, with their 1-based line numbers.
pub(crate) fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty())
}

/// Parses a float field, naming the line and field on failure. `NaN` parses (as NaN).
pub(crate) fn parse_f64(path: &Path, line: usize, field: &str, s: &str) -> Result<f64> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| DataError::parse(path, line, format!("{field}: `{s}` is not a number")))
}
