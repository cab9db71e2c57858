//! `configs/train/sam_vit_l_kitti.toml` is the paper's recipe: its data, crops, batch, epochs
//! (as steps), learning rates and loss hyper-parameters equal the numbers the paper prints.
//! Each number below sits beside the sentence of `SMFormer.tex` it comes from; when the paper
//! source is at hand (`SMF_PAPER_TEX`, or `../shared/paper/SMFormer.tex` beside the workspace)
//! the sentences are also checked to be quoted verbatim.

use smf_data::kitti::Split;
use smf_data::sceneflow::{Ft3dSplit, Pass, Subset};
use smf_data::spec::DataSpec;
use smf_train::TrainConfig;

/// `(quote from the paper, the number as printed there)`.
const QUOTES: &[(&str, &str)] = &[
    ("is a synthetic dataset comprising 35454 training pairs", "35454"),
    ("We randomly cropped patches of size $320 \\times 640$ for training.", "320 \\times 640"),
    ("For KITTI 2012, it contains 194 training samples", "194"),
    ("KITTI 2015 contains 200 training samples", "200"),
    ("the mixed KITTI 2012 and 2015 training sets are used for training (394 image pairs)", "394"),
    ("We randomly cropped patches of size $320 \\times 832$ for training.", "320 \\times 832"),
    ("The initial learning rate is set to $1\\times10^{-3}$ for 10 epochs and decreased to $1\\times10^{-4}$ for another 5 epochs.", "10 epochs"),
    ("The initial learning rate is set to $1\\times10^{-4}$ for 40 epochs and decreased to $1\\times10^{-5}$ for another 160 epochs.", "160 epochs"),
    ("with $\\beta_{1}$= 0.9 and $\\beta_{2}$ = 0.999 and a batch size of 8.", "batch size of 8"),
    ("$\\lambda_{1}$ = $\\lambda_{3}$ = $\\lambda_{4}$ = 1 and $\\lambda_{2}$ = 10", "$\\lambda_{2}$ = 10"),
    ("we empirically set $N$ = 60, $K$ = 6000, and $\\tau$ = 0.07.", "$K$ = 6000"),
    ("a momentum coefficient commonly set to 0.999", "0.999"),
    ("within a window size $50\\times50$", "50\\times50"),
    ("hyper-parameter $\\alpha$ is empirically set to 0.85", "0.85"),
    ("a gradually increased occlusion ratio $\\alpha$ (0 to 0.15)", "0.15"),
    ("we set $\\tau_{warp}$ to 3 pixel", "3 pixel"),
];

/// §4.1 / §4.3, as numbers.
const SCENEFLOW_PAIRS: usize = 35454;
const KITTI2012_PAIRS: usize = 194;
const KITTI2015_PAIRS: usize = 200;
const KITTI_MIXED_PAIRS: usize = 394;
const BATCH: usize = 8;
/// FlyingThings3D TRAIN, Monkaa and Driving as distributed (the paper gives only their sum).
const SCENEFLOW_PARTS: [(Subset, usize); 3] = [(Subset::FlyingThings3D, 22390), (Subset::Monkaa, 8664), (Subset::Driving, 4400)];

/// Optimiser steps in `epochs` epochs of `pairs` at batch `BATCH` (the loader drops the last
/// incomplete batch).
fn steps(epochs: u64, pairs: usize) -> u64 {
    epochs * (pairs / BATCH) as u64
}

fn normalise(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[test]
fn the_quotes_hold_the_numbers_and_match_the_paper_source() {
    for (quote, number) in QUOTES {
        assert!(quote.contains(number), "{number:?} is not in {quote:?}");
    }
    assert_eq!(KITTI2012_PAIRS + KITTI2015_PAIRS, KITTI_MIXED_PAIRS);
    assert_eq!(SCENEFLOW_PARTS.iter().map(|p| p.1).sum::<usize>(), SCENEFLOW_PAIRS);
    let candidates = [std::env::var_os("SMF_PAPER_TEX").map(std::path::PathBuf::from), Some(smf_core::workspace_root().join("../shared/paper/SMFormer.tex"))];
    let Some(tex) = candidates.into_iter().flatten().find(|p| p.is_file()) else {
        eprintln!("note: SMFormer.tex not found (set SMF_PAPER_TEX): the quotes were not compared with the source");
        return;
    };
    let text = normalise(&std::fs::read_to_string(&tex).unwrap());
    for (quote, _) in QUOTES {
        assert!(text.contains(&normalise(quote)), "{} does not contain {quote:?}", tex.display());
    }
}

#[test]
fn the_paper_config_has_the_papers_data_crops_batch_schedule_and_losses() {
    let path = smf_core::workspace_root().join("configs/train/sam_vit_l_kitti.toml");
    let cfg = TrainConfig::load(Some(&path)).unwrap();
    assert_eq!((cfg.model.as_str(), cfg.optim.beta1, cfg.optim.beta2), ("sam_vit_l", 0.9, 0.999));

    // pre-training: all of SceneFlow, 320×640, 10 epochs at 1e-3 then 5 at 1e-4
    let pre = cfg.pretrain.as_ref().expect("[pretrain]");
    let DataSpec::Concat { parts, weights: None } = &pre.data else { panic!("pretrain.data must concatenate SceneFlow's parts without weights: {:?}", pre.data) };
    let subsets: Vec<(Subset, Option<Ft3dSplit>)> = parts
        .iter()
        .map(|p| match p {
            DataSpec::Sceneflow { subset, pass: Pass::Final, split, .. } => (*subset, *split),
            other => panic!("not a SceneFlow final-pass part: {other:?}"),
        })
        .collect();
    assert_eq!(subsets, vec![(Subset::FlyingThings3D, Some(Ft3dSplit::Train)), (Subset::Monkaa, None), (Subset::Driving, None)]);
    assert_eq!((pre.batch_size, pre.crop), (BATCH, [320, 640]));
    assert_eq!(pre.steps, steps(10 + 5, SCENEFLOW_PAIRS));
    assert_eq!((pre.schedule.lr, pre.schedule.milestone_steps(pre.steps)), (1e-3, vec![(steps(10, SCENEFLOW_PAIRS), 1e-4)]));
    assert_eq!(pre.schedule.warmup_steps.of(pre.steps), 0);

    // fine-tuning: KITTI 2012 + 2015 training mixed, 320×832, 40 epochs at 1e-4 then 160 at 1e-5
    let fine = cfg.finetune.as_ref().expect("[finetune]");
    let DataSpec::Concat { parts, weights: None } = &fine.data else { panic!("finetune.data must mix KITTI 2012 and 2015 without weights: {:?}", fine.data) };
    assert!(
        matches!(parts.as_slice(), [DataSpec::Kitti2012 { split: Split::Training, .. }, DataSpec::Kitti2015 { split: Split::Training, .. }]),
        "{parts:?}"
    );
    assert_eq!((fine.batch_size, fine.crop), (BATCH, [320, 832]));
    assert_eq!(fine.steps, steps(40 + 160, KITTI_MIXED_PAIRS));
    assert_eq!((fine.schedule.lr, fine.schedule.milestone_steps(fine.steps)), (1e-4, vec![(steps(40, KITTI_MIXED_PAIRS), 1e-5)]));
    assert_eq!(fine.occlusion_ramp(), steps(40, KITTI_MIXED_PAIRS), "α ramps over the first learning-rate phase");

    // §3.3–3.5
    let l = &cfg.losses;
    let w = (l.weights.photo, l.weights.smooth, l.weights.contrastive, l.weights.disparity_difference);
    assert_eq!(w, (1.0, 10.0, 1.0, 1.0), "λ1..λ4");
    let c = &l.contrastive;
    assert_eq!((c.in_image_negatives, c.queue_size, c.temperature, c.negative_window, c.momentum, c.positive_radius), (60, 6000, 0.07, 50, 0.999, 1));
    assert_eq!((l.photometric.alpha, l.disparity_difference.tau_warp), (0.85, 3.0));
    assert_eq!(cfg.augment.max_occlusion_ratio, 0.15);

    // the run folder and checkpoints store the config as TOML: concat specs survive the round trip
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("stored.toml");
    std::fs::write(&copy, cfg.to_toml().unwrap()).unwrap();
    assert_eq!(TrainConfig::load(Some(&copy)).unwrap(), cfg);
}
