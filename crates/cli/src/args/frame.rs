//! The framing and test-time-augmentation flags of `eval`, `predict` and `serve`, and
//! `import --framing`.

use clap::{Args, ValueEnum};

/// Which square of an image the network sees (the model card's framing unless overridden),
/// and the test-time augmentation of its passes.
#[derive(Debug, Clone, Args)]
pub struct FramingArgs {
    /// Override the model card's framing: a crop (centred on the image unless
    /// --crop-centre says otherwise) or the image's centred square resized to the input.
    #[arg(long, value_enum)]
    pub framing: Option<FramingKind>,
    /// A crop's side in source pixels, resized to the network's input (default: the
    /// input's side, one source pixel per input pixel).
    #[arg(long, value_name = "PX")]
    pub crop_size: Option<usize>,
    /// A crop's centre: `image`, `X,Y` in source pixels, or (eval only) `labels`, the
    /// dataset's protocol (the field's Cornell evaluation crops around the grasps).
    #[arg(long, value_name = "image|labels|X,Y", allow_hyphen_values = true)]
    pub crop_centre: Option<gtpcl_data::CropCentre>,
    #[command(flatten)]
    pub level: gtpcl_infer::card::LevelArgs,
    /// Test-time augmentation: the maps averaged over the image's mirror (flip, 2 passes),
    /// its quarter turns (turns, 4) or both (d4, 8), each turned back first.
    #[arg(long, value_enum, default_value = "off")]
    pub tta: gtpcl_learn::tta::Tta,
}

/// `--framing`'s values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FramingKind {
    /// A crop (Cornell's convention).
    Crop,
    /// The centred square of the shorter side resized (Jacquard's).
    Resize,
}

impl FramingArgs {
    /// The frame for a model with `card`; `labels` only where the images have them.
    pub fn resolve<N>(
        &self,
        card: &gtpcl_infer::ModelCard<N>,
        labels: bool,
    ) -> anyhow::Result<gtpcl_data::Frame> {
        use gtpcl_data::{CropCentre, Frame};
        if !labels && self.crop_centre == Some(CropCentre::Labels) {
            anyhow::bail!("--crop-centre labels: this command's images have no labels; give image or X,Y");
        }
        let framing = self.framing.map(FramingKind::framing);
        let level = card.levelling(self.level.choice());
        Frame::resolve(card.framing, framing, self.crop_size, self.crop_centre)
            .and_then(|f| f.levelled(level, card.modality))
            .map_err(|e| match e {
                gtpcl_data::DataError::Invalid(f) => anyhow::anyhow!("--{}: {}", f.field, f.msg),
                e => e.into(),
            })
    }
}

impl FramingKind {
    /// The card's value.
    pub fn framing(self) -> gtpcl_data::Framing {
        match self {
            FramingKind::Crop => gtpcl_data::Framing::CropAroundLabels,
            FramingKind::Resize => gtpcl_data::Framing::Resize,
        }
    }
}
