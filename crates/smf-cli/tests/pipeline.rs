//! The user's path end to end with the real engine: `smf train` (one step of the embedded
//! defaults — the main job: the shipped `dinov2_vit_s` weights adapted with the SGBM teacher, on a
//! Middlebury-layout crop of Motorcycle, beside the SGBM reference line) writes a training
//! checkpoint; `smf eval` on that scene reproduces the trainer's own evaluation line; `smf infer`
//! picks the network from the checkpoint's run state; `smf convert` turns the checkpoint into plain
//! weights that `smf infer` reads to the same disparity as the training checkpoint itself.

mod common;

use common::*;
use smf_data::formats::read_disparity;

const SHORT_RUN: &str = r#"
extends = "default"
init = "WEIGHTS"
[finetune]
steps = 1
crop = [64, 128]
checkpoint_every = 1
[finetune.data]
kind = "middlebury"
root = "SCENE"
[eval.data]
kind = "middlebury"
root = "SCENE"
"#;

/// `epe=<x>` and `bad2=<y>` of the trainer's `eval motorcycle stage=finetune output=<output> ...` line.
fn trainer_eval(stderr_and_stdout: &str, output: &str) -> (f64, f64) {
    let head = format!("eval motorcycle stage=finetune output={output} ");
    let line = stderr_and_stdout.lines().find(|l| l.starts_with(&head)).unwrap_or_else(|| panic!("no {head:?} line"));
    let field = |k: &str| line.split_whitespace().find_map(|w| w.strip_prefix(k)).unwrap().parse::<f64>().unwrap();
    (field("epe="), field("bad2="))
}

#[test]
fn train_then_eval_convert_and_infer_with_the_real_training_checkpoint() {
    let dir = scratch().join("pipeline");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("motorcycle");
    let pair = write_crop(&dir.join("crop"), smf_data::Crop { x: 250, y: 150, width: 320, height: 192 });
    std::fs::create_dir_all(&scene).unwrap();
    for (from, to) in [(&pair.left, "im0.png"), (&pair.right, "im1.png"), (&pair.gt, "disp0GT.pfm"), (&pair.calib, "calib.txt")] {
        std::fs::copy(from, scene.join(to)).unwrap();
    }
    // the teacher's and the reference's map, as `smf teacher` writes it
    let sgbm = scene.join("im0.sgbm.pfm");
    smf_core::reference::run_script("sgbm.py", &["--left", s(&scene.join("im0.png")), "--right", s(&scene.join("im1.png")), "--out", s(&sgbm), "--max-disp", "64"]).unwrap();
    let weights = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let cfg = dir.join("short.toml");
    std::fs::write(&cfg, SHORT_RUN.replace("SCENE", s(&scene)).replace("WEIGHTS", s(&weights))).unwrap();
    let run = dir.join("run");
    let (out, err) = ok(&["train", "--config", s(&cfg), "--out-dir", s(&run), "--quiet", "--device", "cpu"]);
    let text = format!("{out}\n{err}");
    assert!(text.lines().any(|l| l.starts_with("reference motorcycle method=opencv_sgbm ") && l.contains(" density=")), "{text}");
    // the same map with its holes filled by the devkit's interpolation, scored the same way
    let filled_line = text.lines().find(|l| l.starts_with("reference motorcycle method=opencv_sgbm_filled ")).expect("no filled reference line");
    let filled_bad2: f64 = filled_line.split_whitespace().find_map(|w| w.strip_prefix("bad2=")).unwrap().parse().unwrap();
    let sgbm_map = smf_data::teacher::read_classical_map(&sgbm, 320, 192).unwrap();
    let gt = read_disparity(&scene.join("disp0GT.pfm")).unwrap();
    let dense = smf_data::metrics::filled(&sgbm_map).unwrap();
    let expect = smf_data::metrics::evaluate_map(&dense.data, &gt, None, &Default::default()).unwrap();
    assert!((expect.bad2() - filled_bad2).abs() < 0.006 && expect.missing == 0, "{} vs printed {filled_bad2}", expect.bad2());
    // and then the output's own last filter, the colour-weighted median: the fair classical line
    let post_line = text.lines().find(|l| l.starts_with("reference motorcycle method=opencv_sgbm_postprocessed ")).expect("no postprocessed reference line");
    let post_bad2: f64 = post_line.split_whitespace().find_map(|w| w.strip_prefix("bad2=")).unwrap().parse().unwrap();
    let guide = smf_data::formats::read_image(scene.join("im0.png")).unwrap().rgb_tensor("im0").unwrap().unsqueeze(0);
    let post = smf_core::weighted_median::weighted_median(&dense.tensor().unwrap(), &guide, &smf_stereo::predictor::WEIGHTED_MEDIAN).unwrap();
    let post = Vec::<f32>::try_from(post.flatten(0, -1)).unwrap();
    let expect = smf_data::metrics::evaluate_map(&post, &gt, None, &Default::default()).unwrap();
    assert!((expect.bad2() - post_bad2).abs() < 0.006, "{} vs printed {post_bad2}", expect.bad2());
    assert!(text.lines().any(|l| l.starts_with("eval motorcycle stage=pretrain ")), "the shipped weights are scored first: {text}");
    let ck = run.join("checkpoints/finetune-step00000001.safetensors");
    assert!(ck.is_file(), "{err}");
    // the main job prints the network's own map and its output, the occlusion-filled map; `smf
    // eval` reproduces both
    for (output, flags) in [("network", &[][..]), ("occlusion_filled", &["--fill-occlusions", "--fill-with", ".sgbm.pfm", "--arbitrate"][..])] {
        let (epe, bad2) = trainer_eval(&text, output);
        let (table, _) = ok(&[&["eval", "--dataset", "middlebury", "--root", s(&scene), "--checkpoint", s(&ck), "--device", "cpu"][..], flags].concat());
        let all: Vec<f64> = table.lines().find(|l| l.starts_with("all")).unwrap().split_whitespace().skip(1).take(6).map(|v| v.parse().unwrap()).collect();
        assert!((all[2] - bad2).abs() < 0.006, "{output}: bad2.0 {} vs trainer {bad2}\n{table}", all[2]);
        assert!((all[4] - epe).abs() < 6e-4, "{output}: avgerr {} vs trainer {epe}\n{table}", all[4]);
    }

    let plain = dir.join("plain.safetensors");
    ok(&["convert", "--input", s(&ck), "--output", s(&plain), "--config", "dinov2_vit_s"]);
    let infer = |ckpt: &std::path::Path, name: &str, extra: &[&str]| {
        let path = dir.join(name);
        let mut args = vec!["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&path), "--checkpoint", s(ckpt), "--device", "cpu"];
        args.extend_from_slice(extra);
        let (_, err) = ok(&args);
        (read_disparity(&path).unwrap(), err)
    };
    let (from_training, err) = infer(&ck, "from_training.pfm", &[]);
    let (from_plain, _) = infer(&plain, "from_plain.pfm", &["--config", "dinov2_vit_s"]);
    assert!(err.contains("network \"dinov2_vit_s\" from the checkpoint's run state"), "{err}");
    assert_eq!(from_training.data, from_plain.data);

    // the label-free line's agreement with the SGBM map is the prediction scored against that map
    let line = text.lines().find(|l| l.starts_with("label-free motorcycle stage=finetune ")).expect("no label-free finetune line");
    let printed: f64 = line.split_whitespace().find_map(|w| w.strip_prefix("opencv_sgbm_bad2=")).expect("no agreement field").parse().unwrap();
    let map = smf_data::teacher::read_classical_map(&sgbm, from_training.width, from_training.height).unwrap();
    let against = smf_data::metrics::evaluate_map(&from_training.data, &map, None, &Default::default()).unwrap();
    assert!(against.pixels > 0 && (against.bad2() - printed).abs() < 0.006, "{} vs printed {printed}", against.bad2());
    let printed: f64 = line.split_whitespace().find_map(|w| w.strip_prefix("opencv_sgbm_filled_bad2=")).expect("no filled agreement field").parse().unwrap();
    let against = smf_data::metrics::evaluate_map(&from_training.data, &smf_data::metrics::filled(&map).unwrap(), None, &Default::default()).unwrap();
    assert!(against.missing == 0 && (against.bad2() - printed).abs() < 0.006, "{} vs printed {printed}", against.bad2());
}
