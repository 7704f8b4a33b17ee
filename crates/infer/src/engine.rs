//! The network behind one trait: an [`Engine`] turns a batch of network inputs into the
//! four grasp maps, and a [`Detector`] frames an image for it as the model was trained,
//! averages over test-time transforms and detects grasps. Two engines exist: libtorch
//! (`gtpcl_learn::infer::Predictor`, which trains too) and ONNX Runtime
//! ([`crate::onnx::OnnxEngine`], for deployment without libtorch).

use crate::card::ModelCard;
use crate::error::Result;
use crate::tta::{forward_tta, Tta};
use gtpcl_data::transform::{make_view, Affine, Augmentation, View};
use gtpcl_data::{Frame, Sample};
use gtpcl_grasp::postprocess::{detect_grasps, GraspMaps, PostprocessConfig};
use gtpcl_grasp::Grasp;

/// A network that maps inputs to grasp maps.
pub trait Engine: Send {
    /// The engine's name (`libtorch`, `onnxruntime`).
    fn name(&self) -> &'static str;

    /// The model card of the network it runs (untyped network).
    fn card(&self) -> &ModelCard;

    /// Runs the network on `batch` inputs laid out `(B, C, S, S)` row-major (C and S as
    /// the card says) and gives one set of maps per input, each `S × S`.
    fn forward(&mut self, input: &[f32], batch: usize) -> Result<Vec<GraspMaps>>;
}

/// The `(C, S)` of `card`'s input, once `input` is checked to hold `batch` of them: every
/// engine's first check of [`Engine::forward`].
pub fn input_shape(
    engine: &'static str,
    card: &ModelCard,
    input: &[f32],
    batch: usize,
) -> Result<(usize, usize)> {
    let (c, s) = (card.modality.channels(), card.input_size);
    if input.len() != batch * c * s * s {
        let msg = format!("{} input values for {batch} × {c} × {s} × {s}", input.len());
        return Err(crate::error::InferError::Engine { engine, msg });
    }
    Ok((c, s))
}

/// Maps a grasp through an affine map (centre, angle and lengths alike).
pub fn map_grasp(g: &Grasp, a: &Affine) -> Grasp {
    let mut out = g.to_rect().transformed(a.a, a.b).to_grasp();
    out.quality = g.quality;
    out
}

/// What [`Detector::predict`] gives for one image.
#[derive(Debug, Clone)]
pub struct Prediction {
    /// The view the network saw.
    pub view: View,
    /// The four maps.
    pub maps: GraspMaps,
    /// Grasps in view pixels, best first.
    pub view_grasps: Vec<Grasp>,
    /// The same grasps in source pixels.
    pub grasps: Vec<Grasp>,
}

/// An engine with how images are framed for it and which test-time transforms are
/// averaged: what `predict` and the service run.
pub struct Detector {
    /// The network.
    pub engine: Box<dyn Engine>,
    /// How an image is framed: the card's framing, crops centred on the image, unless the
    /// user overrode it.
    pub frame: Frame,
    /// Test-time augmentation of every forward pass (`--tta`).
    pub tta: Tta,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("engine", &self.engine.name())
            .field("frame", &self.frame)
            .field("tta", &self.tta)
            .finish()
    }
}

impl Detector {
    /// `engine` with its card's deployment framing and no test-time augmentation.
    pub fn new(engine: Box<dyn Engine>) -> Self {
        let frame = engine.card().deploy_frame();
        Detector { engine, frame, tta: Tta::Off }
    }

    /// The model card.
    pub fn card(&self) -> &ModelCard {
        self.engine.card()
    }

    /// The maps of one `(C, S, S)` input, averaged over [`Detector::tta`]'s transforms.
    pub fn maps(&mut self, input: &[f32]) -> Result<GraspMaps> {
        let s = self.card().input_size;
        let engine = &mut self.engine;
        forward_tta(input, s, self.tta, |x| {
            let mut m = engine.forward(x, 1)?;
            Ok(m.remove(0))
        })
    }

    /// Frames and normalises one image as the model was trained ([`Detector::frame`],
    /// the card's modality and input size), runs the network and detects up to
    /// `max_grasps`.
    pub fn predict(
        &mut self,
        sample: &Sample,
        post: &PostprocessConfig,
        max_grasps: usize,
    ) -> Result<Prediction> {
        let (modality, size) = (self.card().modality, self.card().input_size);
        let view = make_view(sample, self.frame, &Augmentation::NONE, size)?;
        let input = view.input(modality)?;
        let maps = self.maps(&input)?;
        let view_grasps = detect_grasps(&maps, post, max_grasps);
        let inv = view.affine.inverse();
        let grasps = view_grasps.iter().map(|g| map_grasp(g, &inv)).collect();
        Ok(Prediction { view, maps, view_grasps, grasps })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grasps_map_back_through_the_inverse_view() {
        let a = Affine { a: [[0.5, 0.0], [0.0, 0.5]], b: [10.0, -4.0] };
        let g = Grasp { quality: 0.7, ..Grasp::new(100.0, 60.0, 0.3, 40.0, 20.0) };
        let v = map_grasp(&g, &a);
        assert!((v.x - 60.0).abs() < 1e-9 && (v.y - 26.0).abs() < 1e-9);
        assert!((v.opening - 20.0).abs() < 1e-9 && (v.jaw - 10.0).abs() < 1e-9);
        assert!((v.angle - 0.3).abs() < 1e-9 && v.quality == 0.7);
        let back = map_grasp(&v, &a.inverse());
        assert!((back.x - 100.0).abs() < 1e-9 && (back.opening - 40.0).abs() < 1e-9);
        // A 90° turn of the view turns the grasp by 90°.
        let turn = Affine { a: [[0.0, -1.0], [1.0, 0.0]], b: [0.0, 0.0] };
        let t = map_grasp(&Grasp::new(0.0, 0.0, 0.0, 10.0, 5.0), &turn);
        assert!((gtpcl_grasp::angle_difference(t.angle, std::f64::consts::FRAC_PI_2)).abs() < 1e-9);
    }
}
