use gtpcl_data::formats::{Dataset, ScanOptions};
use gtpcl_data::io;
use std::time::Instant;
fn main() {
    let ds = Dataset::open(
        std::path::Path::new("../../../shared/data/jacquard-samples"),
        ScanOptions::default(),
    )
    .unwrap();
    let r = &ds.samples[0];
    for _ in 0..3 {
        let t = Instant::now();
        let b = io::read_bytes(r.rgb.as_ref().unwrap()).unwrap();
        let t1 = t.elapsed();
        let _img = io::rgb_from_dynamic(
            r.rgb.as_ref().unwrap(),
            io::decode_png_bytes(r.rgb.as_ref().unwrap(), &b).unwrap(),
        )
        .unwrap();
        let t2 = t.elapsed();
        let db = io::read_bytes(r.depth.as_ref().unwrap()).unwrap();
        let t3 = t.elapsed();
        let _d = io::depth_tiff_from_bytes(r.depth.as_ref().unwrap(), &db).unwrap();
        let t4 = t.elapsed();
        let gl = io::read_text(r.labels.as_ref().unwrap()).unwrap();
        let _ =
            gtpcl_data::formats::jacquard::parse_grasps(r.labels.as_ref().unwrap(), &gl).unwrap();
        let t5 = t.elapsed();
        println!(
            "read {:?} png {:?} readtiff {:?} tiff {:?} labels {:?}",
            t1,
            t2 - t1,
            t3 - t2,
            t4 - t3,
            t5 - t4
        );
    }
}
