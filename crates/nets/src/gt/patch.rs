//! Convolutions whose kernel equals their stride, written as one matrix product over
//! non-overlapping patches (the patch merge of the stem, the spatial reductions of
//! shunted attention, and the decoder's k4 s4 / k2 s2 transposed convolutions). The
//! weights keep their convolution shapes and names; only the arithmetic is arranged so
//! that tokens stay in `(B, H·W, C)` (= channels-last) layout without a transpose.

use tch::nn;
use tch::Tensor;

/// `conv` (kernel = stride = r, no padding) on an NCHW map, giving tokens.
///
/// # Shapes
/// `x`: `(B, C, H, W)` with H, W multiples of r → `(B, H/r · W/r, C_out)`, and H/r, W/r.
pub fn conv_nchw_to_tokens(x: &Tensor, conv: &nn::Conv2D, r: i64) -> (Tensor, i64, i64) {
    let (b, c, h, w) = x.size4().expect("(B, C, H, W)");
    let (h2, w2) = (h / r, w / r);
    let patches = x
        .view([b, c, h2, r, w2, r])
        .permute([0, 2, 4, 1, 3, 5]) // (B, H/r, W/r, C, r, r)
        .reshape([b, h2 * w2, c * r * r]);
    let co = conv.ws.size()[0];
    let wt = conv.ws.view([co, c * r * r]); // (C_out, C·r·r): the conv weight's own order
    (patches.linear(&wt, conv.bs.as_ref()), h2, w2)
}

/// `conv` (kernel = stride = r) on tokens of an `h × w` grid, giving tokens.
///
/// # Shapes
/// `x`: `(B, h·w, C)` → `(B, h/r · w/r, C_out)`.
pub fn conv_tokens(x: &Tensor, h: i64, w: i64, conv: &nn::Conv2D, r: i64) -> Tensor {
    let (b, _, c) = x.size3().expect("(B, N, C)");
    let (h2, w2) = (h / r, w / r);
    let patches = x
        .view([b, h2, r, w2, r, c])
        .permute([0, 1, 3, 2, 4, 5]) // (B, h/r, w/r, r, r, C)
        .reshape([b, h2 * w2, r * r * c]);
    let co = conv.ws.size()[0];
    let wt = conv.ws.permute([0, 2, 3, 1]).reshape([co, r * r * c]); // (C_out, r·r·C)
    patches.linear(&wt, conv.bs.as_ref())
}

/// `convt` (transposed, kernel = stride = k, no padding) on pixels as rows, without
/// moving a pixel: each input row becomes its k·k output pixels, in order (a, b) — `a`
/// rows down, `b` columns right of the input pixel's block. Layers that act per pixel
/// (batch norm, ReLU, 1×1 convolutions, further kernel = stride transposed
/// convolutions) can go on in this order; one permute of the last, narrow output puts
/// the pixels in place. So the decoder never rearranges its widest tensors.
///
/// # Shapes
/// `x`: `(P, C)` → `(P·k·k, C_out)`, row `p·k·k + a·k + b`.
pub fn conv_transpose_rows(x: &Tensor, convt: &nn::ConvTranspose2D, k: i64) -> Tensor {
    let co = convt.ws.size()[1];
    let c = x.size()[1];
    let wt = convt.ws.permute([2, 3, 1, 0]).reshape([k * k * co, c]); // (k·k·C_out, C), rows (a, b, co)
    let bias = convt.bs.as_ref().map(|bs| bs.repeat([k * k])); // (k·k·C_out)
    x.linear(&wt, bias.as_ref()).view([-1, co]) // (P·k·k, C_out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::Module;
    use tch::{Device, Kind};

    fn close(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn patch_products_equal_the_convolutions() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let p = vs.root();
        let opts = (Kind::Float, Device::Cpu);
        for r in [2, 4, 8] {
            let conv = nn::conv2d(
                &p / format!("c{r}"),
                6,
                10,
                r,
                nn::ConvConfig { stride: r, ..Default::default() },
            );
            let x = Tensor::randn([2, 6, 16, 24], opts);
            let want = conv.forward(&x).flatten(2, -1).transpose(1, 2);
            let (got, h2, w2) = conv_nchw_to_tokens(&x, &conv, r);
            assert_eq!((h2, w2), (16 / r, 24 / r));
            assert!(close(&got, &want) < 1e-5, "nchw r={r}");
            let tokens = x.permute([0, 2, 3, 1]).reshape([2, 16 * 24, 6]);
            assert!(close(&conv_tokens(&tokens, 16, 24, &conv, r), &want) < 1e-5, "tokens r={r}");
        }
        for k in [2, 4] {
            let cfg = nn::ConvTransposeConfig { stride: k, ..Default::default() };
            let t = nn::conv_transpose2d(&p / format!("t{k}"), 6, 5, k, cfg);
            let x = Tensor::randn([2, 6, 3, 4], opts);
            let want = t.forward(&x); // (2, 5, 3k, 4k)
            let rows = conv_transpose_rows(&x.permute([0, 2, 3, 1]).reshape([2 * 3 * 4, 6]), &t, k);
            assert_eq!(rows.size(), [2 * 3 * 4 * k * k, 5]);
            // Row (n, y, x, a, b) is output pixel (k·y + a, k·x + b).
            let got = rows.view([2, 3, 4, k, k, 5]).permute([0, 5, 1, 3, 2, 4]).reshape([2, 5, 3 * k, 4 * k]);
            assert!(close(&got, &want) < 1e-5, "transposed k={k}");
        }
    }
}
