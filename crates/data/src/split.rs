//! Train / test splits (SPEC §7), written to and read from a JSON file so that a run
//! can be reproduced by someone else on the same data.
//!
//! - image-wise: the ids shuffled by a seed, the last fraction held out;
//! - k-fold: the ids shuffled by a seed and dealt into k folds, one held out;
//! - object-wise: the object ids shuffled by a seed, the images of the last fraction of
//!   objects held out; images without an object id (Cornell without `z.txt`, ivalab)
//!   fall back to contiguous id ranges: a seeded contiguous block of the sorted ids;
//! - sorted: Jacquard's convention, the list sorted by object then image, the last
//!   fraction held out (close to object-wise);
//! - leave-one-object-out: the objects sorted by id, fold k holds out the k-th object
//!   (one fold per object; the protocol for a handful of real objects). On CBRGD an
//!   image's object id is its scene: this is then the dataset's leave-one-scene-out;
//! - leave-one-folder-out: Cornell's folders (image `pcdNNxx` is in folder NN, and each
//!   object is photographed in consecutive numbers, so a folder holds whole objects: close
//!   to object-disjoint), sorted; fold k holds out the k-th folder; validation then holds
//!   out whole training folders. The object-disjoint yardstick for Cornell crops, whose
//!   object ids are unknown;
//! - regrad-seen / regrad-unseen: REGRAD's release folders, training on `train/` and
//!   holding out `seen_valid/` (objects of the training categories) or `unseen_valid/`
//!   (unseen categories), the two subsets the paper reports; other folders are unused.
//!
//! A split may also carry a validation part carved out of its training images
//! ([`with_validation`]): model selection then happens on it and the held-out part is
//! scored once at the end, so no checkpoint is chosen on the images that are reported.
//! Where the outer split holds out objects, validation holds out whole training objects
//! too (selection on unseen objects, as the test asks); otherwise it holds out images.

use crate::error::{DataError, Result};
use crate::io;
use crate::sparse::keyed_seed;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

/// How to split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum SplitKind {
    /// Shuffled images, `test_fraction` held out.
    ImageWise {
        /// Held-out share (0.1 for the usual 90/10).
        test_fraction: f64,
        /// Shuffle seed.
        seed: u64,
    },
    /// Shuffled images in `folds` folds, fold `fold` held out.
    KFold {
        /// Number of folds (5).
        folds: usize,
        /// Held-out fold, `0..folds`.
        fold: usize,
        /// Shuffle seed.
        seed: u64,
    },
    /// Whole objects held out.
    ObjectWise {
        /// Held-out share of objects.
        test_fraction: f64,
        /// Shuffle seed.
        seed: u64,
    },
    /// Sorted by object and image, the tail held out.
    Sorted {
        /// Held-out share.
        test_fraction: f64,
    },
    /// The objects sorted by id; the images of object number `fold` held out.
    LeaveOneObjectOut {
        /// Held-out object, `0..objects`.
        fold: usize,
    },
    /// Cornell's folders sorted (`pcdNNxx` is in folder NN); the images of folder number
    /// `fold` held out.
    LeaveOneFolderOut {
        /// Held-out folder, `0..folders`.
        fold: usize,
    },
    /// REGRAD: `train/` against `seen_valid/`.
    RegradSeen,
    /// REGRAD: `train/` against `unseen_valid/`.
    RegradUnseen,
}

/// A split: image ids for training and for testing, plus how it was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// How it was made.
    pub kind: SplitKind,
    /// Training image ids.
    pub train: Vec<String>,
    /// Held-out image ids.
    pub test: Vec<String>,
    /// Validation image ids, carved out of the training images (empty: none; then
    /// training validates on `test`, the older protocol).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub val: Vec<String>,
}

fn check_fraction(f: f64) -> Result<()> {
    if f > 0.0 && f < 1.0 {
        Ok(())
    } else {
        Err(DataError::invalid("split.test_fraction", format!("{f} is not in (0, 1)")))
    }
}

impl SplitKind {
    /// Checks what can be checked without the data: held-out shares in (0, 1), at
    /// least 2 folds and the held-out fold among them.
    pub fn validate(&self) -> Result<()> {
        match *self {
            SplitKind::ImageWise { test_fraction, .. }
            | SplitKind::ObjectWise { test_fraction, .. }
            | SplitKind::Sorted { test_fraction } => check_fraction(test_fraction),
            SplitKind::KFold { folds, fold, .. } if folds < 2 || fold >= folds => {
                Err(DataError::invalid("split.fold", format!("fold {fold} of {folds} folds")))
            }
            SplitKind::KFold { .. }
            | SplitKind::LeaveOneObjectOut { .. }
            | SplitKind::LeaveOneFolderOut { .. }
            | SplitKind::RegradSeen
            | SplitKind::RegradUnseen => Ok(()),
        }
    }

    /// Whether the split holds out whole objects (so validation should too).
    pub fn by_object(&self) -> bool {
        matches!(
            self,
            SplitKind::ObjectWise { .. }
                | SplitKind::Sorted { .. }
                | SplitKind::LeaveOneObjectOut { .. }
                | SplitKind::RegradSeen
                | SplitKind::RegradUnseen
        )
    }
}

/// Cornell's folder of an image id: `NN` of `pcdNNxx…` (the dataset's own numbering:
/// folder NN holds images pcdNN00–pcdNN99), or `None` for an id of another form.
pub fn cornell_folder(id: &str) -> Option<&str> {
    let digits = id.strip_prefix("pcd")?;
    let b = digits.as_bytes();
    (b.len() >= 4 && b[..4].iter().all(u8::is_ascii_digit)).then(|| &digits[..2])
}

/// The distinct Cornell folders of `items` in sorted order (the fold numbering of
/// leave-one-folder-out), or an error naming an id that is not Cornell's `pcdNNxx`.
pub fn folders(items: &[(String, Option<String>)]) -> Result<Vec<String>> {
    let mut out = std::collections::BTreeSet::new();
    for (id, _) in items {
        match cornell_folder(id) {
            Some(f) => out.insert(f.to_string()),
            None => {
                return Err(DataError::invalid(
                    "split",
                    format!(
                        "image `{id}` is not named like Cornell's pcdNNxx; leave-one-folder-out needs                          Cornell's image numbers"
                    ),
                ))
            }
        };
    }
    Ok(out.into_iter().collect())
}

/// The distinct object ids of `items` in sorted order (the fold numbering of
/// leave-one-object-out), or an error when an image has none.
pub fn objects(items: &[(String, Option<String>)]) -> Result<Vec<String>> {
    let mut objs = std::collections::BTreeSet::new();
    for (id, obj) in items {
        match obj {
            Some(o) => objs.insert(o.clone()),
            None => {
                return Err(DataError::invalid(
                    "split",
                    format!("image `{id}` has no object id; leave-one-object-out needs one for every image"),
                ))
            }
        };
    }
    Ok(objs.into_iter().collect())
}

fn held_out(n: usize, f: f64) -> usize {
    ((n as f64 * f).round() as usize).clamp(1, n.saturating_sub(1).max(1))
}

/// Splits `items` (image id, object id) by `kind`.
pub fn make_split(items: &[(String, Option<String>)], kind: SplitKind) -> Result<Split> {
    if items.len() < 2 {
        return Err(DataError::invalid("split", format!("need at least 2 images, have {}", items.len())));
    }
    let mut ids: Vec<&(String, Option<String>)> = items.iter().collect();
    ids.sort_by(|a, b| a.0.cmp(&b.0));
    let (train, test): (Vec<String>, Vec<String>) = match kind {
        SplitKind::ImageWise { test_fraction, seed } => {
            check_fraction(test_fraction)?;
            let mut v: Vec<String> = ids.iter().map(|i| i.0.clone()).collect();
            v.shuffle(&mut ChaCha8Rng::seed_from_u64(keyed_seed(seed, "image-wise")));
            let k = v.len() - held_out(v.len(), test_fraction);
            let test = v.split_off(k);
            (v, test)
        }
        SplitKind::KFold { folds, fold, seed } => {
            if folds < 2 || fold >= folds || folds > ids.len() {
                return Err(DataError::invalid(
                    "split.fold",
                    format!("fold {fold} of {folds} folds over {} images", ids.len()),
                ));
            }
            let mut v: Vec<String> = ids.iter().map(|i| i.0.clone()).collect();
            v.shuffle(&mut ChaCha8Rng::seed_from_u64(keyed_seed(seed, "k-fold")));
            let (mut tr, mut te) = (Vec::new(), Vec::new());
            for (i, id) in v.into_iter().enumerate() {
                if i * folds / ids.len() == fold {
                    te.push(id)
                } else {
                    tr.push(id)
                }
            }
            (tr, te)
        }
        SplitKind::ObjectWise { test_fraction, seed } => {
            check_fraction(test_fraction)?;
            if ids.iter().all(|i| i.1.is_some()) {
                let mut groups: BTreeMap<&str, Vec<String>> = BTreeMap::new();
                for (id, obj) in ids.iter().map(|i| (&i.0, i.1.as_deref().unwrap())) {
                    groups.entry(obj).or_default().push(id.clone());
                }
                if groups.len() < 2 {
                    return Err(DataError::invalid("split", "an object-wise split needs at least 2 objects"));
                }
                let mut objs: Vec<&str> = groups.keys().copied().collect();
                objs.shuffle(&mut ChaCha8Rng::seed_from_u64(keyed_seed(seed, "object-wise")));
                let k = objs.len() - held_out(objs.len(), test_fraction);
                let test_objs: HashSet<&str> = objs[k..].iter().copied().collect();
                let (mut tr, mut te) = (Vec::new(), Vec::new());
                for (obj, v) in groups {
                    if test_objs.contains(obj) {
                        te.extend(v)
                    } else {
                        tr.extend(v)
                    }
                }
                (tr, te)
            } else {
                let v: Vec<String> = ids.iter().map(|i| i.0.clone()).collect();
                let k = held_out(v.len(), test_fraction);
                let start =
                    ChaCha8Rng::seed_from_u64(keyed_seed(seed, "object-wise")).gen_range(0..=v.len() - k);
                let test = v[start..start + k].to_vec();
                let train = v[..start].iter().chain(&v[start + k..]).cloned().collect();
                (train, test)
            }
        }
        SplitKind::Sorted { test_fraction } => {
            check_fraction(test_fraction)?;
            let mut v: Vec<(String, String)> = ids
                .iter()
                .map(|i| (format!("{}/{}", i.1.as_deref().unwrap_or(""), i.0), i.0.clone()))
                .collect();
            v.sort();
            let mut v: Vec<String> = v.into_iter().map(|p| p.1).collect();
            let k = v.len() - held_out(v.len(), test_fraction);
            let test = v.split_off(k);
            (v, test)
        }
        SplitKind::LeaveOneObjectOut { fold } => {
            let objs = objects(items)?;
            if objs.len() < 2 || fold >= objs.len() {
                return Err(DataError::invalid(
                    "split.fold",
                    format!("fold {fold} of leave-one-object-out over {} objects", objs.len()),
                ));
            }
            let out = &objs[fold];
            let (mut tr, mut te) = (Vec::new(), Vec::new());
            for (id, obj) in ids.iter().map(|i| (&i.0, &i.1)) {
                if obj.as_deref() == Some(out.as_str()) {
                    te.push(id.clone())
                } else {
                    tr.push(id.clone())
                }
            }
            (tr, te)
        }
        SplitKind::LeaveOneFolderOut { fold } => {
            let all = folders(items)?;
            if all.len() < 2 || fold >= all.len() {
                return Err(DataError::invalid(
                    "split.fold",
                    format!("fold {fold} of leave-one-folder-out over {} folders", all.len()),
                ));
            }
            let out = all[fold].as_str();
            ids.iter().map(|i| i.0.clone()).partition(|id| cornell_folder(id) != Some(out))
        }
        SplitKind::RegradSeen | SplitKind::RegradUnseen => {
            let held = if kind == SplitKind::RegradSeen { "seen_valid" } else { "unseen_valid" };
            let part = |name: &str| -> Vec<String> {
                ids.iter()
                    .filter(|i| crate::formats::regrad::release_split(&i.0) == Some(name))
                    .map(|i| i.0.clone())
                    .collect()
            };
            let (tr, te) = (part("train"), part(held));
            if tr.is_empty() || te.is_empty() {
                return Err(DataError::invalid(
                    "split",
                    format!(
                        "a REGRAD release split needs views under train/ and {held}/ (found {} and {})",
                        tr.len(),
                        te.len()
                    ),
                ));
            }
            (tr, te)
        }
    };
    Ok(Split { kind, train, test, val: Vec::new() })
}

/// Moves a seeded share `fraction` of `split`'s training images into its validation
/// part: whole objects when the split holds out objects and the training images have
/// at least two, whole folders when it holds out Cornell folders, single images otherwise; at least one image (or object) each side.
pub fn with_validation(
    mut split: Split,
    items: &[(String, Option<String>)],
    fraction: f64,
    seed: u64,
) -> Result<Split> {
    if !(fraction > 0.0 && fraction < 1.0) {
        return Err(DataError::invalid("val_fraction", format!("{fraction} is not in (0, 1)")));
    }
    if split.train.len() < 2 {
        return Err(DataError::invalid(
            "val_fraction",
            format!("{} training image(s) cannot be split into training and validation", split.train.len()),
        ));
    }
    let object: BTreeMap<&str, Option<&str>> = items.iter().map(|i| (i.0.as_str(), i.1.as_deref())).collect();
    let mut train = std::mem::take(&mut split.train);
    train.sort();
    let mut groups: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let by_object =
        split.kind.by_object() && train.iter().all(|id| object.get(id.as_str()).is_some_and(|o| o.is_some()));
    let by_folder = matches!(split.kind, SplitKind::LeaveOneFolderOut { .. });
    for id in &train {
        let key = match (by_object, object.get(id.as_str())) {
            _ if by_folder => cornell_folder(id).unwrap_or(id).to_string(),
            (true, Some(Some(o))) => o.to_string(),
            _ => id.clone(),
        };
        groups.entry(key).or_default().push(id.clone());
    }
    let groups = if groups.len() < 2 {
        train.iter().map(|id| (id.clone(), vec![id.clone()])).collect()
    } else {
        groups
    };
    let mut keys: Vec<&String> = groups.keys().collect();
    keys.shuffle(&mut ChaCha8Rng::seed_from_u64(keyed_seed(seed, "validation")));
    let k = held_out(keys.len(), fraction);
    let val_keys: HashSet<&String> = keys[keys.len() - k..].iter().copied().collect();
    for (key, ids) in &groups {
        if val_keys.contains(key) {
            split.val.extend(ids.iter().cloned());
        } else {
            split.train.extend(ids.iter().cloned());
        }
    }
    Ok(split)
}

impl Split {
    /// Writes the split as JSON (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text =
            serde_json::to_string_pretty(self).map_err(|e| DataError::invalid("split", e.to_string()))?;
        io::write_atomic(path, text.as_bytes())
    }

    /// Reads a split file and checks it against the dataset's ids: every id must exist,
    /// none may be in both halves.
    pub fn load(path: &Path, known_ids: &HashSet<&str>) -> Result<Split> {
        Split::from_json(path, &io::read_text(path)?, known_ids)
    }

    /// [`Split::load`] against the ids of `ds`'s samples.
    pub fn load_for(path: &Path, ds: &crate::formats::Dataset) -> Result<Split> {
        let known: HashSet<&str> = ds.samples.iter().map(|s| s.id.as_str()).collect();
        Split::load(path, &known)
    }

    /// Parses and checks split JSON read from `path` (see [`Split::load`]).
    pub fn from_json(path: &Path, text: &str, known_ids: &HashSet<&str>) -> Result<Split> {
        let s: Split =
            serde_json::from_str(text).map_err(|e| DataError::parse(path, e.line(), e.to_string()))?;
        let train: HashSet<&str> = s.train.iter().map(String::as_str).collect();
        for id in s.train.iter().chain(&s.test) {
            if !known_ids.contains(id.as_str()) {
                return Err(DataError::in_file(path, format!("id {id}"), "not in the dataset"));
            }
        }
        for id in s.val.iter() {
            if !known_ids.contains(id.as_str()) {
                return Err(DataError::in_file(path, format!("id {id}"), "not in the dataset"));
            }
        }
        if let Some(id) = s.test.iter().find(|id| train.contains(id.as_str())) {
            return Err(DataError::in_file(path, format!("id {id}"), "is in both train and test"));
        }
        let test: HashSet<&str> = s.test.iter().map(String::as_str).collect();
        if let Some(id) = s.val.iter().find(|id| train.contains(id.as_str()) || test.contains(id.as_str())) {
            return Err(DataError::in_file(
                path,
                format!("id {id}"),
                "is in validation and also in train or test",
            ));
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn items(n: usize, objects: bool) -> Vec<(String, Option<String>)> {
        (0..n).map(|i| (format!("img{i:03}"), objects.then(|| format!("obj{}", i / 5)))).collect()
    }

    fn disjoint_cover(s: &Split, n: usize) {
        let all: HashSet<&String> = s.train.iter().chain(&s.test).collect();
        assert_eq!(all.len(), n);
        assert_eq!(s.train.len() + s.test.len(), n);
    }

    #[test]
    fn image_wise_is_seeded() {
        let it = items(50, false);
        let a = make_split(&it, SplitKind::ImageWise { test_fraction: 0.1, seed: 1 }).unwrap();
        assert_eq!(a.test.len(), 5);
        disjoint_cover(&a, 50);
        assert_eq!(a, make_split(&it, SplitKind::ImageWise { test_fraction: 0.1, seed: 1 }).unwrap());
        assert_ne!(
            a.test,
            make_split(&it, SplitKind::ImageWise { test_fraction: 0.1, seed: 2 }).unwrap().test
        );
    }

    #[test]
    fn leave_one_folder_out_holds_out_cornell_folders() {
        // Folders 01, 02, 06 (sorted: fold 2 is folder 06); ivalab-style stems.
        let it: Vec<(String, Option<String>)> =
            ["pcd0100r_preprocessed_1", "pcd0199r", "pcd0203r", "pcd0601r", "pcd0650r"]
                .iter()
                .map(|s| (s.to_string(), None))
                .collect();
        assert_eq!(folders(&it).unwrap(), ["01", "02", "06"]);
        let s = make_split(&it, SplitKind::LeaveOneFolderOut { fold: 2 }).unwrap();
        assert_eq!(s.test, ["pcd0601r", "pcd0650r"]);
        assert_eq!(s.train, ["pcd0100r_preprocessed_1", "pcd0199r", "pcd0203r"]);
        let s = make_split(&it, SplitKind::LeaveOneFolderOut { fold: 0 }).unwrap();
        assert_eq!(s.test, ["pcd0100r_preprocessed_1", "pcd0199r"]);
        // Validation carves whole training folders: 02 and 06 stay together.
        let v = with_validation(s, &it, 0.3, 0).unwrap();
        fn folder_of(ids: &[String]) -> HashSet<&str> {
            ids.iter().map(|i| cornell_folder(i).unwrap()).collect()
        }
        assert_eq!(folder_of(&v.val).len(), 1);
        assert!(folder_of(&v.val).is_disjoint(&folder_of(&v.train)));
        let err = make_split(&it, SplitKind::LeaveOneFolderOut { fold: 3 }).unwrap_err().to_string();
        assert!(err.contains("3 folders"), "{err}");
        let bad = vec![("img001".to_string(), None), ("pcd0100".to_string(), None)];
        let err = make_split(&bad, SplitKind::LeaveOneFolderOut { fold: 0 }).unwrap_err().to_string();
        assert!(err.contains("img001"), "{err}");
        assert_eq!(cornell_folder("pcd01"), None);
        assert_eq!(cornell_folder("pcd0412d"), Some("04"));
    }

    #[test]
    fn k_folds_partition() {
        let it = items(23, false);
        let mut seen = HashSet::new();
        for f in 0..5 {
            let s = make_split(&it, SplitKind::KFold { folds: 5, fold: f, seed: 3 }).unwrap();
            disjoint_cover(&s, 23);
            for t in s.test {
                assert!(seen.insert(t));
            }
        }
        assert_eq!(seen.len(), 23);
        assert!(make_split(&it, SplitKind::KFold { folds: 5, fold: 5, seed: 3 }).is_err());
    }

    #[test]
    fn object_wise_keeps_objects_whole() {
        let it = items(40, true);
        let s = make_split(&it, SplitKind::ObjectWise { test_fraction: 0.25, seed: 9 }).unwrap();
        disjoint_cover(&s, 40);
        let obj = |id: &String| it.iter().find(|i| &i.0 == id).unwrap().1.clone().unwrap();
        let test_objs: HashSet<String> = s.test.iter().map(obj).collect();
        assert_eq!(test_objs.len(), 2);
        assert!(s.train.iter().all(|id| !test_objs.contains(&obj(id))));
        // Without object ids: a contiguous block.
        let s =
            make_split(&items(40, false), SplitKind::ObjectWise { test_fraction: 0.25, seed: 9 }).unwrap();
        let nums: Vec<usize> = s.test.iter().map(|t| t[3..].parse().unwrap()).collect();
        assert!(nums.windows(2).all(|w| w[1] == w[0] + 1));
    }

    #[test]
    fn sorted_holds_out_the_tail_by_object() {
        let it = vec![
            ("0_b".to_string(), Some("b".to_string())),
            ("1_a".to_string(), Some("a".to_string())),
            ("0_a".to_string(), Some("a".to_string())),
            ("1_b".to_string(), Some("b".to_string())),
        ];
        let s = make_split(&it, SplitKind::Sorted { test_fraction: 0.5 }).unwrap();
        assert_eq!(s.train, ["0_a", "1_a"]);
        assert_eq!(s.test, ["0_b", "1_b"]);
    }

    #[test]
    fn leave_one_object_out_holds_out_each_object_once() {
        let it = items(30, true); // 6 objects of 5 images
        let mut seen = HashSet::new();
        for f in 0..6 {
            let s = make_split(&it, SplitKind::LeaveOneObjectOut { fold: f }).unwrap();
            disjoint_cover(&s, 30);
            assert_eq!(s.test.len(), 5);
            let obj = |id: &String| it.iter().find(|i| &i.0 == id).unwrap().1.clone().unwrap();
            let held: HashSet<String> = s.test.iter().map(obj).collect();
            assert_eq!(held.len(), 1);
            assert_eq!(held.iter().next().unwrap(), &format!("obj{f}"));
            assert!(seen.insert(held.into_iter().next().unwrap()));
        }
        assert!(make_split(&it, SplitKind::LeaveOneObjectOut { fold: 6 }).is_err());
        let e = make_split(&items(10, false), SplitKind::LeaveOneObjectOut { fold: 0 }).unwrap_err();
        assert!(e.to_string().contains("no object id"), "{e}");
    }

    #[test]
    fn validation_is_carved_from_training_objects_or_images() {
        let it = items(30, true);
        let s = make_split(&it, SplitKind::LeaveOneObjectOut { fold: 2 }).unwrap();
        let test = s.test.clone();
        let v = with_validation(s, &it, 0.2, 0).unwrap();
        assert_eq!(v.test, test);
        assert_eq!(v.val.len(), 5, "one whole training object of five");
        let obj = |id: &String| it.iter().find(|i| &i.0 == id).unwrap().1.clone().unwrap();
        let val_objs: HashSet<String> = v.val.iter().map(obj).collect();
        assert_eq!(val_objs.len(), 1);
        assert!(!val_objs.contains("obj2"));
        assert!(v.train.iter().all(|id| !val_objs.contains(&obj(id))));
        let all: HashSet<&String> = v.train.iter().chain(&v.val).chain(&v.test).collect();
        assert_eq!(all.len(), 30);
        // Image-wise outer split: validation holds out images, seeded.
        let s = make_split(&it, SplitKind::ImageWise { test_fraction: 0.1, seed: 0 }).unwrap();
        let a = with_validation(s.clone(), &it, 0.25, 4).unwrap();
        assert_eq!(a.val.len(), 7);
        assert_eq!(a, with_validation(s.clone(), &it, 0.25, 4).unwrap());
        assert_ne!(a.val, with_validation(s.clone(), &it, 0.25, 5).unwrap().val);
        assert!(with_validation(s, &it, 1.0, 0).is_err());
    }

    #[test]
    fn file_round_trip_and_validation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("split.json");
        let it = items(10, false);
        let s = make_split(&it, SplitKind::ImageWise { test_fraction: 0.2, seed: 0 }).unwrap();
        s.save(&p).unwrap();
        let known: HashSet<&str> = it.iter().map(|i| i.0.as_str()).collect();
        assert_eq!(Split::load(&p, &known).unwrap(), s);
        let fewer: HashSet<&str> = known.iter().copied().filter(|id| *id != s.test[0]).collect();
        let e = Split::load(&p, &fewer).unwrap_err();
        assert!(e.to_string().contains(&s.test[0]), "{e}");
        std::fs::write(&p, "{\"kind\": 3}").unwrap();
        assert!(Split::load(&p, &known).unwrap_err().to_string().contains("split.json:1"));
    }
}
