//! Tiny random-weight stand-ins with the exact input/output names, element types and
//! ranks of the official GroundingDINO and SAM / MobileSAM ONNX exports, so runners can
//! be tested end to end through ONNX Runtime without the real weights (hundreds of MB,
//! not shipped). Internal widths are tiny; the documented output shapes (900 queries x
//! 256 token slots, 256 x 64 x 64 image embeddings) are kept by default.
//!
//! The numbers these models produce mean nothing, except where a spec says otherwise
//! (the SAM decoder's masks follow the box prompt), so tests check structure only.

use crate::{Attr, Dim, ElemType, GraphBuilder, random_weights};

/// The GroundingDINO 6-input export: `img` f32 [B,3,H,W], `input_ids` i64 [B,L],
/// `attention_mask` bool [B,L], `position_ids` i64 [B,L], `token_type_ids` i64 [B,L],
/// `text_token_mask` bool [B,L,L]; outputs `logits` f32 [B,Q,T] (pre-sigmoid, token
/// slots past L are -inf, as upstream pads to its maximum text length) and `boxes` f32
/// [B,Q,4] (normalised cx, cy, w, h).
#[derive(Debug, Clone)]
pub struct GroundingDinoSpec {
    /// Queries Q (900 upstream).
    pub queries: i64,
    /// Token slots T of `logits` (256 upstream).
    pub max_text_len: i64,
    /// Internal feature width.
    pub dim: i64,
    /// Name of the image input (`img` upstream; change it to test name checks).
    pub image_input: String,
    /// Fixed H, W of the image input, or symbolic when `None`.
    pub fixed_hw: Option<(i64, i64)>,
    pub seed: u64,
}

impl Default for GroundingDinoSpec {
    fn default() -> Self {
        GroundingDinoSpec {
            queries: 900,
            max_text_len: 256,
            dim: 8,
            image_input: "img".into(),
            fixed_hw: None,
            seed: 1,
        }
    }
}

fn to_float() -> [(&'static str, Attr); 1] {
    [("to", Attr::Int(ElemType::F32 as i64))]
}

/// Image statistics (per-channel mean and max) drive the queries and the boxes; token
/// ids, positions and token types, averaged over each row of `text_token_mask`, drive
/// the token features; logits are their dot products, -inf where `attention_mask` is
/// false, padded with -inf to `max_text_len` slots.
pub fn grounding_dino(spec: &GroundingDinoSpec) -> Vec<u8> {
    let (q, d, t) = (spec.queries, spec.dim, spec.max_text_len);
    let s = spec.seed;
    let batch = || Dim::Symbolic("batch");
    let tokens = || Dim::Symbolic("tokens");
    let (h, w) = match spec.fixed_hw {
        Some((h, w)) => (Dim::Fixed(h), Dim::Fixed(w)),
        None => (Dim::Symbolic("height"), Dim::Symbolic("width")),
    };
    // Box biases: centres anywhere, sizes mostly a fraction of the image.
    let mut box_bias = random_weights((q * 4) as usize, s + 3, 2.0);
    for (i, b) in box_bias.iter_mut().enumerate() {
        if i % 4 >= 2 {
            *b = -1.5 + *b * 0.4;
        }
    }
    GraphBuilder::new("tiny_grounding_dino", 17)
        .input(&spec.image_input, ElemType::F32, &[batch(), 3.into(), h, w])
        .input("input_ids", ElemType::I64, &[batch(), tokens()])
        .input("attention_mask", ElemType::Bool, &[batch(), tokens()])
        .input("position_ids", ElemType::I64, &[batch(), tokens()])
        .input("token_type_ids", ElemType::I64, &[batch(), tokens()])
        .input(
            "text_token_mask",
            ElemType::Bool,
            &[batch(), tokens(), tokens()],
        )
        .weights_f32(
            "w_q",
            &[6, q * d],
            random_weights((6 * q * d) as usize, s, 0.5),
        )
        .weights_f32(
            "b_q",
            &[q * d],
            random_weights((q * d) as usize, s + 1, 1.0),
        )
        .weights_f32(
            "w_box",
            &[6, q * 4],
            random_weights((6 * q * 4) as usize, s + 2, 0.3),
        )
        .weights_f32("b_box", &[q * 4], box_bias)
        .weights_f32("w_tok", &[1, d], random_weights(d as usize, s + 4, 0.7))
        .weights_f32("b_tok", &[d], random_weights(d as usize, s + 5, 3.0))
        .weights_f32("w_pos", &[1, d], random_weights(d as usize, s + 6, 0.5))
        .weights_f32("w_type", &[1, d], random_weights(d as usize, s + 7, 0.5))
        .weights_i64("q_shape", &[3], vec![-1, q, d])
        .weights_i64("box_shape", &[3], vec![-1, q, 4])
        .weights_i64("axis_1", &[1], vec![1])
        .weights_i64("axis_2", &[1], vec![2])
        .weights_i64("one", &[1], vec![1])
        .weights_i64("two", &[1], vec![2])
        .weights_i64("slots", &[1], vec![t])
        .weights_i64("zeros5", &[5], vec![0; 5])
        .weights_f32("neg_inf", &[], vec![f32::NEG_INFINITY])
        // image -> queries, boxes
        .node(
            "GlobalAveragePool",
            &[&spec.image_input],
            &["img_mean"],
            &[],
        )
        .node("GlobalMaxPool", &[&spec.image_input], &["img_max"], &[])
        .node(
            "Concat",
            &["img_mean", "img_max"],
            &["img_stats4"],
            &[("axis", Attr::Int(1))],
        )
        .node(
            "Flatten",
            &["img_stats4"],
            &["img_stats"],
            &[("axis", Attr::Int(1))],
        )
        .node("MatMul", &["img_stats", "w_q"], &["q0"], &[])
        .node("Add", &["q0", "b_q"], &["q1"], &[])
        .node("Reshape", &["q1", "q_shape"], &["queries"], &[])
        .node("MatMul", &["img_stats", "w_box"], &["bx0"], &[])
        .node("Add", &["bx0", "b_box"], &["bx1"], &[])
        .node("Sigmoid", &["bx1"], &["bx2"], &[])
        .node("Reshape", &["bx2", "box_shape"], &["boxes"], &[])
        // text -> token features
        .node("Cast", &["input_ids"], &["ids_f"], &to_float())
        .node("Unsqueeze", &["ids_f", "axis_2"], &["ids_u"], &[])
        .node("MatMul", &["ids_u", "w_tok"], &["tok0"], &[])
        .node("Add", &["tok0", "b_tok"], &["tok1"], &[])
        .node("Sin", &["tok1"], &["tok2"], &[])
        .node("Cast", &["position_ids"], &["pos_f"], &to_float())
        .node("Unsqueeze", &["pos_f", "axis_2"], &["pos_u"], &[])
        .node("MatMul", &["pos_u", "w_pos"], &["pos_e"], &[])
        .node("Cast", &["token_type_ids"], &["type_f"], &to_float())
        .node("Unsqueeze", &["type_f", "axis_2"], &["type_u"], &[])
        .node("MatMul", &["type_u", "w_type"], &["type_e"], &[])
        .node("Sum", &["tok2", "pos_e", "type_e"], &["tok_feat"], &[])
        .node("Cast", &["text_token_mask"], &["mix"], &to_float())
        .node(
            "ReduceSum",
            &["mix", "axis_2"],
            &["mix_rows"],
            &[("keepdims", Attr::Int(1))],
        )
        .node("Div", &["mix", "mix_rows"], &["mix_n"], &[])
        .node("MatMul", &["mix_n", "tok_feat"], &["text_feat"], &[])
        .node(
            "Transpose",
            &["text_feat"],
            &["text_t"],
            &[("perm", Attr::Ints(vec![0, 2, 1]))],
        )
        // logits
        .node("MatMul", &["queries", "text_t"], &["core"], &[])
        .node("Unsqueeze", &["attention_mask", "axis_1"], &["am"], &[])
        .node("Where", &["am", "core", "neg_inf"], &["masked"], &[])
        .node("Shape", &["input_ids"], &["ids_shape"], &[])
        .node("Slice", &["ids_shape", "one", "two"], &["len"], &[])
        .node("Sub", &["slots", "len"], &["pad_len"], &[])
        .node(
            "Concat",
            &["zeros5", "pad_len"],
            &["pads"],
            &[("axis", Attr::Int(0))],
        )
        .node("Pad", &["masked", "pads", "neg_inf"], &["logits"], &[])
        .output("logits", ElemType::F32, &[batch(), q.into(), t.into()])
        .output("boxes", ElemType::F32, &[batch(), q.into(), 4.into()])
        .build()
}

/// The SAM / MobileSAM image encoder without embedded pre-processing: one input f32
/// [1,3,S,S] (normalised, padded), output `image_embeddings` f32 [1,E,S/p,S/p].
#[derive(Debug, Clone)]
pub struct SamEncoderSpec {
    /// Input name: `input_image` in samexporter exports, `images`, `image` or `x` in
    /// others.
    pub input_name: String,
    /// S (1024 upstream).
    pub image_size: i64,
    /// E (256 upstream).
    pub embed_dim: i64,
    /// p (16 upstream, giving 64 x 64).
    pub patch: i64,
    pub seed: u64,
}

impl Default for SamEncoderSpec {
    fn default() -> Self {
        SamEncoderSpec {
            input_name: "input_image".into(),
            image_size: 1024,
            embed_dim: 256,
            patch: 16,
            seed: 11,
        }
    }
}

/// Patch means then a 1x1 convolution.
pub fn sam_encoder(spec: &SamEncoderSpec) -> Vec<u8> {
    let (s, e, p) = (spec.image_size, spec.embed_dim, spec.patch);
    GraphBuilder::new("tiny_sam_encoder", 17)
        .input(
            &spec.input_name,
            ElemType::F32,
            &[1.into(), 3.into(), s.into(), s.into()],
        )
        .weights_f32(
            "w",
            &[e, 3, 1, 1],
            random_weights((e * 3) as usize, spec.seed, 0.5),
        )
        .weights_f32("b", &[e], random_weights(e as usize, spec.seed + 1, 0.2))
        .node(
            "AveragePool",
            &[&spec.input_name],
            &["patches"],
            &[
                ("kernel_shape", Attr::Ints(vec![p, p])),
                ("strides", Attr::Ints(vec![p, p])),
            ],
        )
        .node("Conv", &["patches", "w", "b"], &["image_embeddings"], &[])
        .output(
            "image_embeddings",
            ElemType::F32,
            &[1.into(), e.into(), (s / p).into(), (s / p).into()],
        )
        .build()
}

/// The SAM decoder export: `image_embeddings` f32 [1,E,G,G], `point_coords` f32 [1,N,2]
/// (in the S frame), `point_labels` f32 [1,N], `mask_input` f32 [1,1,4G,4G],
/// `has_mask_input` f32 [1], `orig_im_size` f32 [2] (h, w); outputs `masks` f32
/// [1,M,h,w] (logits), `iou_predictions` f32 [1,M], `low_res_masks` f32 [1,M,4G,4G].
///
/// Not random where it matters: low-res mask m is positive inside the axis-aligned box
/// spanned by the first two points, grown by `grow_px[m]` pixels of the S frame (plus
/// a small random term from the embeddings); `iou_predictions` is `iou[m]` plus a tiny
/// term from the labels. `masks` is upstream's post-processing (upscale to S, crop the
/// resized image, resize to h x w) done in the graph.
#[derive(Debug, Clone)]
pub struct SamDecoderSpec {
    pub embed_dim: i64,
    /// G (64 upstream).
    pub grid: i64,
    /// S (1024 upstream).
    pub image_size: i64,
    /// Growth of each mask beyond the box, pixels of the S frame (M = its length).
    pub grow_px: Vec<f32>,
    /// Predicted IoU of each mask.
    pub iou: Vec<f32>,
    /// Whether to emit `low_res_masks` (upstream does).
    pub low_res_output: bool,
    pub seed: u64,
}

impl Default for SamDecoderSpec {
    fn default() -> Self {
        SamDecoderSpec {
            embed_dim: 256,
            grid: 64,
            image_size: 1024,
            grow_px: vec![-12.0, 0.0, 12.0, 24.0],
            iou: vec![0.5, 0.9, 0.6, 0.3],
            low_res_output: true,
            seed: 21,
        }
    }
}

pub fn sam_decoder(spec: &SamDecoderSpec) -> Vec<u8> {
    let (e, g, s) = (spec.embed_dim, spec.grid, spec.image_size);
    let m = spec.grow_px.len() as i64;
    assert_eq!(spec.iou.len() as i64, m, "one iou per mask");
    let low = 4 * g;
    let cell = s as f32 / low as f32;
    let n = || Dim::Symbolic("num_points");
    // A logit of 1 per cell: mask m's edge sits grow_px[m] outside the box.
    let offsets: Vec<f32> = spec.grow_px.iter().map(|px| px / cell).collect();
    let mut b = GraphBuilder::new("tiny_sam_decoder", 17)
        .input(
            "image_embeddings",
            ElemType::F32,
            &[1.into(), e.into(), g.into(), g.into()],
        )
        .input("point_coords", ElemType::F32, &[1.into(), n(), 2.into()])
        .input("point_labels", ElemType::F32, &[1.into(), n()])
        .input(
            "mask_input",
            ElemType::F32,
            &[1.into(), 1.into(), low.into(), low.into()],
        )
        .input("has_mask_input", ElemType::F32, &[1.into()])
        .input("orig_im_size", ElemType::F32, &[2.into()])
        .weights_i64("idx0", &[], vec![0])
        .weights_i64("idx1", &[], vec![1])
        .weights_i64("i0", &[1], vec![0])
        .weights_i64("i1", &[1], vec![1])
        .weights_i64("i2", &[1], vec![2])
        .weights_i64("cell_shape", &[4], vec![1, 1, 1, 1])
        .weights_i64("row_shape", &[4], vec![1, 1, 1, low])
        .weights_i64("col_shape", &[4], vec![1, 1, low, 1])
        .weights_f32("zero", &[], vec![0.0])
        .weights_f32("low_f", &[], vec![low as f32])
        .weights_f32("one_f", &[], vec![1.0])
        .weights_f32("half", &[], vec![0.5])
        .weights_f32("cell", &[], vec![cell])
        .weights_f32("inv_cell", &[], vec![1.0 / cell])
        .weights_f32("offsets", &[1, m, 1, 1], offsets)
        .weights_f32(
            "w_emb",
            &[m, e, 1, 1],
            random_weights((m * e) as usize, spec.seed, 0.01),
        )
        .weights_f32("b_emb", &[m], vec![0.0; m as usize])
        .weights_f32("up4", &[4], vec![1.0, 1.0, 4.0, 4.0])
        .weights_f32("iou_bias", &[1, m], spec.iou.clone())
        .weights_f32("label_w", &[], vec![1e-3])
        .weights_f32("size_s", &[1], vec![s as f32])
        .weights_i64("zeros2", &[2], vec![0, 0])
        .weights_i64("axes23", &[2], vec![2, 3])
        .weights_i64("batch_masks", &[2], vec![1, m])
        // box corners from the first two points
        .node(
            "Gather",
            &["point_coords", "idx0"],
            &["p0"],
            &[("axis", Attr::Int(1))],
        )
        .node(
            "Gather",
            &["point_coords", "idx1"],
            &["p1"],
            &[("axis", Attr::Int(1))],
        )
        .node("Min", &["p0", "p1"], &["lo"], &[])
        .node("Max", &["p0", "p1"], &["hi"], &[]);
    for (name, src, start, end) in [
        ("lo_x", "lo", "i0", "i1"),
        ("lo_y", "lo", "i1", "i2"),
        ("hi_x", "hi", "i0", "i1"),
        ("hi_y", "hi", "i1", "i2"),
    ] {
        let tmp = format!("{name}_s");
        b = b
            .node("Slice", &[src, start, end, "i1"], &[&tmp], &[])
            .node("Reshape", &[&tmp, "cell_shape"], &[name], &[]);
    }
    b = b
        // cell centres in the S frame
        .node("Range", &["zero", "low_f", "one_f"], &["r"], &[])
        .node("Add", &["r", "half"], &["r_c"], &[])
        .node("Mul", &["r_c", "cell"], &["coord"], &[])
        .node("Reshape", &["coord", "row_shape"], &["gx"], &[])
        .node("Reshape", &["coord", "col_shape"], &["gy"], &[])
        .node("Sub", &["gx", "lo_x"], &["d_l"], &[])
        .node("Sub", &["hi_x", "gx"], &["d_r"], &[])
        .node("Sub", &["gy", "lo_y"], &["d_t"], &[])
        .node("Sub", &["hi_y", "gy"], &["d_b"], &[])
        .node("Min", &["d_l", "d_r", "d_t", "d_b"], &["inside_px"], &[])
        .node("Mul", &["inside_px", "inv_cell"], &["inside"], &[])
        .node("Add", &["inside", "offsets"], &["box_logits"], &[])
        // a small image-dependent term, and the (optional) previous mask
        .node(
            "Conv",
            &["image_embeddings", "w_emb", "b_emb"],
            &["emb_m"],
            &[],
        )
        .node(
            "Resize",
            &["emb_m", "", "up4"],
            &["emb_up"],
            &[("mode", Attr::Str("linear".into()))],
        )
        .node("Mul", &["mask_input", "has_mask_input"], &["prev"], &[])
        .node(
            "Sum",
            &["box_logits", "emb_up", "prev"],
            &["low_res_masks"],
            &[],
        )
        .node("ReduceMean", &["point_labels"], &["label_mean"], &[])
        .node("Mul", &["label_mean", "label_w"], &["label_term"], &[])
        .node(
            "Add",
            &["iou_bias", "label_term"],
            &["iou_predictions"],
            &[],
        )
        // upstream post-processing: upscale, crop the resized image, resize
        .node(
            "Resize",
            &["low_res_masks", "", "up4"],
            &["up"],
            &[("mode", Attr::Str("linear".into()))],
        )
        .node(
            "ReduceMax",
            &["orig_im_size"],
            &["long_side"],
            &[("keepdims", Attr::Int(1))],
        )
        .node("Div", &["size_s", "long_side"], &["scale"], &[])
        .node("Mul", &["orig_im_size", "scale"], &["resized_f"], &[])
        .node("Add", &["resized_f", "half"], &["resized_r"], &[])
        .node("Floor", &["resized_r"], &["resized_fl"], &[])
        .node(
            "Cast",
            &["resized_fl"],
            &["resized"],
            &[("to", Attr::Int(7))],
        )
        .node(
            "Slice",
            &["up", "zeros2", "resized", "axes23"],
            &["cropped"],
            &[],
        )
        .node(
            "Cast",
            &["orig_im_size"],
            &["orig_hw"],
            &[("to", Attr::Int(7))],
        )
        .node(
            "Concat",
            &["batch_masks", "orig_hw"],
            &["out_sizes"],
            &[("axis", Attr::Int(0))],
        )
        .node(
            "Resize",
            &["cropped", "", "", "out_sizes"],
            &["masks"],
            &[("mode", Attr::Str("linear".into()))],
        )
        .output(
            "masks",
            ElemType::F32,
            &[1.into(), m.into(), Dim::Symbolic("h"), Dim::Symbolic("w")],
        )
        .output("iou_predictions", ElemType::F32, &[1.into(), m.into()]);
    if spec.low_res_output {
        b = b.output(
            "low_res_masks",
            ElemType::F32,
            &[1.into(), m.into(), low.into(), low.into()],
        );
    }
    b.build()
}
