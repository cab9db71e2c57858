//! The case lists of `cargo xtask bench`: the comparisons at their sizes, the CUDA headline
//! additions, and a tiny smoke list for the tests.

use crate::case::Case;
use smf_vfm::dinov2::Dinov2Config;
use smf_vfm::SamConfig;

/// The default list (issue #9): SAM ViT-B at 512×768, DINOv2-S at 518×518 (all 12 blocks, so both
/// sides run the same depth), CFNet's volumes / cascade volume / hourglass at their KITTI-size
/// (384×1248) shapes, the CFNet baseline on a 256×512 Motorcycle crop, and three whole SMFormer
/// networks against the whole-network reference: `tiny` at 256×512, the main job's `dinov2_vit_s`
/// at 512×768 (Motorcycle's evaluation size) and `sam_vit_b` at 384×1248 (KITTI), and one training
/// step of the main job (`dinov2_vit_s`, its 256×448 crop, the dual-branch objective). On CUDA the
/// KITTI-size ViT-L encoder and `sam_vit_l` forward (the headline number) are added. With `bf16`
/// (issue #27) the encoder, the main job's network and its training step follow again under bf16
/// autocast ([`Case::Bf16`]).
pub fn default_cases(cuda: bool, bf16: bool) -> Vec<Case> {
    let mut cases = vec![
        Case::Sam { cfg: SamConfig::vit_b(), h: 512, w: 768 },
        Case::Dinov2 { cfg: Dinov2Config::vit_s().with_taps(&[2, 5, 8, 11]), h: 518, w: 518 },
        Case::GwcVolume { c: 160, h: 48, w: 156, d: 24, groups: 40 },
        Case::ConcatVolume { c: 12, h: 48, w: 156, d: 24 },
        Case::WarpedVolume { c: 160, cc: 12, h: 96, w: 312, k: 16, groups: 40, top: 47 },
        Case::Hourglass { c: 32, d: 16, h: 96, w: 312 },
        Case::Cfnet { h: 256, w: 512, maxdisp: 192 },
        Case::SmFormer { preset: "tiny".into(), h: 256, w: 512 },
        Case::SmFormer { preset: "dinov2_vit_s".into(), h: 512, w: 768 },
        Case::SmFormer { preset: "sam_vit_b".into(), h: 384, w: 1248 },
        Case::TrainStep { preset: "dinov2_vit_s".into(), h: 256, w: 448 },
    ];
    if !cuda {
        cases.push(Case::Onnx { h: 256, w: 512 });
        cases.extend(motorcycle_cases());
    }
    if bf16 {
        let twins: Vec<Case> = cases.iter().filter(|c| matches!(c, Case::Dinov2 { .. } | Case::TrainStep { .. }) || c.name() == "smformer_dinov2_vit_s_512x768").cloned().collect();
        cases.extend(twins.into_iter().map(|c| Case::Bf16(Box::new(c))));
    }
    if cuda {
        cases.push(Case::Sam { cfg: SamConfig::vit_l(), h: 384, w: 1248 });
        cases.push(Case::Cfnet { h: 384, w: 1248, maxdisp: 192 });
        cases.push(Case::SmFormer { preset: "sam_vit_l".into(), h: 384, w: 1248 });
    }
    cases
}

/// Issue 37's lines on the whole Motorcycle pair (CPU; ours alone): the shipped network, the main
/// job's output (`--fill-occlusions --fill-with .sgbm.pfm --arbitrate`) by each check (`--check
/// left-right`, `left-right-shared`, `single-pass`), and the weighted median and the census
/// arbitration each by its fast and its exact path.
pub fn motorcycle_cases() -> Vec<Case> {
    use crate::case::Work;
    [Work::Network, Work::MainJob, Work::MainJobShared, Work::MainJobSinglePass, Work::WeightedMedian { exact: false }, Work::WeightedMedian { exact: true }, Work::Census { exact: false }, Work::Census { exact: true }].into_iter().map(Case::Motorcycle).collect()
}

/// Small versions of every kind with a reference, for the harness's end-to-end test.
pub fn smoke_cases() -> Vec<Case> {
    vec![
        Case::Sam { cfg: SamConfig::tiny(), h: 64, w: 96 },
        Case::Dinov2 { cfg: Dinov2Config::tiny(), h: 56, w: 84 },
        Case::GwcVolume { c: 8, h: 6, w: 20, d: 5, groups: 4 },
        Case::ConcatVolume { c: 4, h: 6, w: 20, d: 5 },
        Case::WarpedVolume { c: 8, cc: 4, h: 6, w: 20, k: 4, groups: 4, top: 9 },
        Case::Hourglass { c: 4, d: 8, h: 8, w: 12 },
        Case::Cfnet { h: 64, w: 128, maxdisp: 64 },
        Case::SmFormer { preset: "tiny".into(), h: 64, w: 256 },
        Case::TrainStep { preset: "tiny".into(), h: 64, w: 256 },
        Case::Onnx { h: 64, w: 128 },
        Case::Bf16(Box::new(Case::Dinov2 { cfg: Dinov2Config::tiny(), h: 56, w: 84 })),
        Case::Bf16(Box::new(Case::SmFormer { preset: "tiny".into(), h: 64, w: 256 })),
        Case::Bf16(Box::new(Case::TrainStep { preset: "tiny".into(), h: 64, w: 256 })),
    ]
}

/// Whether the default list takes the bf16 cases: on CUDA, on a CPU with native bf16, or when a
/// pattern of `--only` names them (on a CPU that emulates bf16 they take many times the fp32 time).
pub fn wants_bf16(cuda: bool, patterns: &[String]) -> bool {
    cuda || smf_core::cpu::native_bf16() == Some(true) || patterns.iter().any(|p| p.contains("bf16"))
}

/// What `smf-bench --smoke` runs (the device check's CPU dry run among others): the smoke cases
/// (every kind the device runs) but the onnxruntime case (CPU only, and the device's python has no
/// onnxruntime).
pub fn smoke_cli_cases() -> Vec<Case> {
    smoke_cases().into_iter().filter(|c| !matches!(c, Case::Onnx { .. })).collect()
}

/// Keep the cases whose name contains one of `patterns` (all of them when `patterns` is empty).
pub fn select(cases: Vec<Case>, patterns: &[String]) -> Vec<Case> {
    cases.into_iter().filter(|c| patterns.is_empty() || patterns.iter().any(|p| c.name().contains(p.as_str()))).collect()
}
