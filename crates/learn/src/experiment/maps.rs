//! Fig. 3 of the paper: quality and angle maps of the same images without and with PCL.

use super::RunResult;
use crate::error::{LearnError, Result};
use crate::run::files;

/// Fig. 3: for up to three validation images (seed 0), the view with each model's best
/// grasp, then the quality and angle maps of GT (no PCL) and of GT-PCL, one row each.
pub(super) fn maps_picture(runs: &[RunResult]) -> Result<gtpcl_data::image::RgbImage> {
    use crate::infer::Predictor;
    use gtpcl_grasp::postprocess::{decode_maps, PostprocessConfig};
    use gtpcl_picture::draw::{colour_map, diverging, hstack, viridis, vstack};
    let pick = |row: &str| runs.iter().find(|r| r.row == row && r.seed == 0).map(|r| r.dir.clone());
    let (Some(plain), Some(pcl)) = (pick("GT"), pick("GT-PCL")) else {
        return Err(LearnError::config("experiment", "maps needs the GT and GT-PCL runs of seed 0"));
    };
    let ck = crate::checkpoint::load(&plain.join(files::BEST))?;
    let ds = crate::train::open_dataset(&ck.config)?;
    let split = crate::train::resolve_split(&ds, &ck.config)?;
    let idx = crate::train::positions(&ds, &split.test)?;
    let models = [
        Predictor::load(&plain.join(files::BEST), tch::Device::Cpu)?,
        Predictor::load(&pcl.join(files::BEST), tch::Device::Cpu)?,
    ];
    let post = PostprocessConfig::default();
    let pcfg = ck.config.data.pipeline(0, false);
    let mut rows = Vec::new();
    for &i in idx.iter().take(3) {
        let ex = gtpcl_data::pipeline::make_example(&ds, i, &pcfg, 0, false)?;
        let s = pcfg.size as i64;
        let x = tch::Tensor::from_slice(&ex.input).view([1, pcfg.modality.channels() as i64, s, s]);
        let mut panels = vec![ex.view.display_rgb()];
        for (k, m) in models.iter().enumerate() {
            let maps = crate::infer::output_maps(&m.forward(&x)).remove(0);
            let d = decode_maps(&maps, &post);
            let angle: Vec<f32> = d.angle.iter().map(|a| a / std::f32::consts::FRAC_PI_2).collect();
            let mut q = colour_map(&d.quality, pcfg.size, viridis);
            if let Some(best) = gtpcl_grasp::postprocess::detect_grasps(&maps, &post, 1).first() {
                let c = gtpcl_picture::plot::PALETTE[k];
                gtpcl_picture::draw::draw_rect(&mut panels[0], &best.to_rect(), c, c);
            }
            let label = if k == 0 { "GT (blue)" } else { "GT-PCL (orange)" };
            gtpcl_picture::font::draw_text(&mut q, 3, 3, label, [255, 255, 255], 1);
            panels.push(q);
            panels.push(colour_map(&angle, pcfg.size, diverging));
        }
        rows.push(hstack(&panels, 4));
    }
    if rows.is_empty() {
        return Err(LearnError::config("experiment", "the split has no validation images for the maps"));
    }
    Ok(vstack(&rows, 4))
}
