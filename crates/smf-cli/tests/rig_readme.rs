//! The README's "From a raw rig to trusted depth" as a rig owner runs it: a rig folder in a
//! temporary directory outside the checkout — ten raw pairs rendered by OpenCV
//! (scripts/rectify_scene.py: distorted cameras, the right one turned, a textured plane at a known
//! depth) and their `stereo.yml` —, the README's `mine.toml` (its step count and crop made small,
//! nothing else changed), and the README's five commands run verbatim in that folder with the `smf`
//! binary. Every output is checked: the split, the teacher maps and the range they were computed
//! with, the run folder, the label-free scores, and the disparity, confidence and depth of every
//! pair against the plane's known disparity and depth. The README's `smf range` block runs after
//! step 1 and its one-pair "Rectifying your own rig" block at the end, both as written in the same
//! folder.

mod common;

use common::*;
use smf_data::formats::read_disparity;
use smf_data::Calibration;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The README between `## <title>` and the next `## `.
fn readme_section(title: &str) -> String {
    let text = std::fs::read_to_string(smf_core::workspace_root().join("README.md")).unwrap();
    let start = text.find(&format!("## {title}")).unwrap_or_else(|| panic!("README has no section {title:?}"));
    let rest = &text[start + 3..];
    rest[..rest.find("\n## ").unwrap_or(rest.len())].to_string()
}

/// The first fenced block of `section` whose fence is "```<lang>".
fn code_block(section: &str, lang: &str) -> String {
    let fence = format!("```{lang}\n");
    let start = section.find(&fence).unwrap_or_else(|| panic!("no ```{lang} block")) + fence.len();
    section[start..start + section[start..].find("```").unwrap()].to_string()
}

/// The `smf …` commands of a shell block (continued lines joined), split into words as a shell
/// would for what they use: blanks, single quotes, and `#` comments.
fn commands(block: &str) -> Vec<Vec<String>> {
    let joined = block.replace("\\\n", " ");
    joined.lines().map(str::trim).filter(|l| l.starts_with("smf ")).map(words).collect()
}

fn words(line: &str) -> Vec<String> {
    let (mut out, mut word, mut quoted, mut any) = (Vec::new(), String::new(), false, false);
    for c in line.chars() {
        match c {
            '\'' => (quoted, any) = (!quoted, true),
            '#' if !quoted && !any => break,
            c if c.is_whitespace() && !quoted => {
                if any {
                    out.push(std::mem::take(&mut word));
                }
                any = false;
            }
            c => (word, any) = (word + &c.to_string(), true),
        }
    }
    if any {
        out.push(word);
    }
    out
}

/// libtorch threads of the rig's commands: the walk-through is one long test that runs alone, so
/// it takes both cores where the other tests of the crate take one each.
const RIG_THREADS: i32 = 2;

/// Run `smf` (argv without the leading `smf`) in `dir`; require success; (stdout, stderr).
fn run_in(dir: &Path, argv: &[String]) -> (String, String) {
    let o = Command::new(BIN).args(argv).current_dir(dir).env("OMP_NUM_THREADS", RIG_THREADS.to_string()).output().unwrap();
    let (out, err) = (stdout(&o), stderr(&o));
    assert!(o.status.success(), "smf {argv:?} in {} failed:\n{err}", dir.display());
    (out, err)
}

/// Ten raw pairs (`raw/left/0001.png` …, `raw/right/…`) of the rendered rig and its `stereo.yml`;
/// returns the plane's disparity and depth after rectification.
fn render_rig(rig: &Path) -> (f64, f64) {
    let textures = smf_core::workspace_root().join("data/textures");
    let names = ["gravel", "brick", "grass", "coffee", "astronaut", "chelsea", "rocket", "coins", "cell", "moon"];
    let mut truth = serde_json::Value::Null;
    for (i, name) in names.iter().enumerate() {
        let tex = textures.join(format!("{name}.png"));
        assert!(tex.is_file(), "{} is missing: run `cargo xtask data`", tex.display());
        let render = rig.join(format!("render{i}"));
        truth = serde_json::from_str(&smf_core::reference::run_script("rectify_scene.py", &[s(&tex), s(&render)]).unwrap()).unwrap();
        for view in ["left", "right"] {
            let dir = rig.join("raw").join(view);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::rename(render.join(format!("{view}.png")), dir.join(format!("{:04}.png", i + 1))).unwrap();
        }
        std::fs::rename(render.join("rig.yml"), rig.join("stereo.yml")).unwrap();
        std::fs::remove_dir_all(&render).unwrap();
    }
    (truth["disparity"].as_f64().unwrap(), truth["z0"].as_f64().unwrap())
}

/// The README's `mine.toml` with only its step count, crop and learning-rate milestone made small.
fn small_mine_toml() -> String {
    let block = code_block(&readme_section("Training on your own rig"), "toml");
    assert!(block.starts_with("# mine.toml"), "the README's first toml block of the section is mine.toml:\n{block}");
    let mut v: toml::Table = block.parse().unwrap();
    let ft = v.get_mut("finetune").and_then(toml::Value::as_table_mut).expect("[finetune]");
    ft.insert("steps".into(), 2.into());
    ft.insert("crop".into(), toml::Value::Array(vec![96.into(), 192.into()]));
    if let Some(s) = ft.get_mut("schedule").and_then(toml::Value::as_table_mut) {
        s.remove("milestones");
    }
    toml::to_string(&v).unwrap()
}

fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == ext)).collect();
    v.sort();
    v
}

fn median(mut v: Vec<f32>) -> f64 {
    v.retain(|x| x.is_finite());
    assert!(!v.is_empty());
    v.sort_by(f32::total_cmp);
    v[v.len() / 2] as f64
}

/// `key=<number>` of a `key=value …` line.
fn field(line: &str, key: &str) -> f64 {
    line.split_whitespace().find_map(|w| w.strip_prefix(&format!("{key}="))).unwrap_or_else(|| panic!("no {key}= in {line:?}")).parse().unwrap()
}

#[test]
fn the_readme_rig_commands_run_as_written_outside_the_checkout() {
    let tmp = tempfile::tempdir().unwrap();
    let rig = tmp.path().join("rig");
    assert!(!rig.starts_with(smf_core::workspace_root()), "the rig folder is outside the checkout");
    let (d0, z0) = render_rig(&rig);
    std::fs::write(rig.join("mine.toml"), small_mine_toml()).unwrap();
    let cmds = commands(&code_block(&readme_section("From a raw rig to trusted depth"), "sh"));
    let verbs: Vec<&str> = cmds.iter().map(|c| c[1].as_str()).collect();
    assert_eq!(verbs, ["rectify", "teacher", "train", "eval", "infer"], "the README's five commands");

    // 1. rectify, every 10th pair held back
    let (_, err) = run_in(&rig, &cmds[0][1..]);
    assert!(err.contains("10 pair(s) rectified (1 held back in"), "{err}");
    let rect = rig.join("rect");
    assert_eq!((files(&rect.join("left"), "png").len(), files(&rect.join("right"), "png").len()), (9, 9));
    assert_eq!(files(&rect.join("val/left"), "png"), [rect.join("val/left/0010.png")]);
    assert!(rect.join("val/right/0010.png").is_file());
    let calib = Calibration::read(rect.join("calib.txt")).unwrap();

    // the README's `smf range` block on the rectified pairs
    let range_cmds = commands(&code_block(&readme_section("The disparity range, measured"), "sh"));
    assert_eq!(range_cmds.len(), 1, "{range_cmds:?}");
    let (out, _) = run_in(&rig, &range_cmds[0][1..]);
    let measured: f64 = out.trim().parse().unwrap_or_else(|_| panic!("smf range printed {out:?}"));
    assert!(measured >= d0 && measured <= 64.0, "smf range: {measured} px for a plane at {d0:.2} px");

    // 2. the teacher, its range measured (max_disp = "auto"): every map, close to the plane's disparity
    let (_, err) = run_in(&rig, &cmds[1][1..]);
    let line = err.lines().find(|l| l.starts_with("teacher: [finetune] max_disp = \"auto\" is ")).unwrap_or_else(|| panic!("no range line:\n{err}"));
    let range: f64 = line.split_whitespace().nth(6).unwrap().parse().unwrap();
    println!("{line}");
    assert!(range >= d0 && range <= 64.0, "range {range} px for a plane at {d0:.2} px");
    // nine teacher maps and the held-back pair's, which the main job's occlusion fill reads (`fill_with`)
    assert!(err.contains("teacher: 10 map(s) written, 0 up to date"), "{err}");
    assert!(rect.join("val/left/0010.sgbm.pfm").is_file());
    for l in files(&rect.join("left"), "png") {
        let map = read_disparity(l.with_extension("sgbm.pfm")).unwrap();
        let m = median(map.data.clone());
        assert!((m - d0).abs() < 1.0, "{}: SGBM median {m} vs the plane's {d0}", l.display());
    }
    // the config's relative paths are its folder's, wherever smf runs
    let (_, err) = run_in(tmp.path(), &["teacher".into(), "--config".into(), s(&rig.join("mine.toml")).into()]);
    assert!(err.contains("teacher: 0 map(s) written, 10 up to date"), "{err}");

    // 3. fine-tune: the teacher's maps are there, so no teacher step; a label-free evaluation
    let (out, err) = run_in(&rig, &cmds[2][1..]);
    let text = format!("{out}\n{err}");
    assert!(!text.contains("running `smf teacher` first"), "{text}");
    let eval = text.lines().find(|l| l.starts_with("label-free rig_val stage=finetune ")).unwrap_or_else(|| panic!("no label-free line:\n{text}"));
    assert!(field(eval, "photo").is_finite(), "{eval}");
    let run = rig.join("runs/my_rig");
    for f in ["config.toml", "metrics.jsonl", "checkpoints/finetune-best.safetensors"] {
        assert!(run.join(f).is_file(), "{f} missing from the run folder:\n{text}");
    }

    // 4. the held-back pair, scored without ground truth
    let (out, _) = run_in(&rig, &cmds[3][1..]);
    let line = out.lines().find(|l| l.starts_with("label-free pairs=1 ")).unwrap_or_else(|| panic!("{out}"));
    let (photo, lr1, valid) = (field(line, "photo"), field(line, "lr1"), field(line, "valid"));
    println!("held-back pair: {line}");
    assert!(photo.is_finite() && photo >= 0.0 && (0.0..=100.0).contains(&lr1) && valid > 50.0, "{line}");

    // 5. disparity, confidence and depth of every pair: the plane's disparity and depth
    let argv: Vec<String> = cmds[4][1..]
        .iter()
        .map(|w| match w.as_str() {
            "F" => calib.f.to_string(),
            "B" => calib.baseline.to_string(),
            w => w.to_string(),
        })
        .collect();
    run_in(&rig, &argv);
    let out = rig.join("out");
    for l in files(&rect.join("left"), "png") {
        let name = l.file_stem().unwrap().to_string_lossy().into_owned();
        let disp = read_disparity(out.join(format!("disp/{name}.pfm"))).unwrap();
        let conf = read_disparity(out.join(format!("conf/{name}.pfm"))).unwrap();
        let depth = read_disparity(out.join(format!("depth/{name}.pfm"))).unwrap();
        let d = median(disp.data.clone());
        assert!((d - d0).abs() < 0.03 * d0, "{name}: disparity {d} vs the plane's {d0}");
        assert!(conf.data.iter().filter(|c| c.is_finite()).all(|c| *c > 0.0 && *c <= 1.0), "{name}: confidence outside (0, 1]");
        let z = median(depth.data.clone());
        println!("{name}: disparity {d:.3} (plane {d0:.3}), depth {z:.4} (plane {z0})");
        assert!((z - z0).abs() < 0.03 * z0, "{name}: depth {z} vs the plane's {z0}");
    }

    // the README's one-pair block of "Rectifying your own rig" (raw/left.png, raw/right.png: the first pair)
    for view in ["left", "right"] {
        std::fs::copy(rig.join(format!("raw/{view}/0001.png")), rig.join(format!("raw/{view}.png"))).unwrap();
    }
    let one = commands(&code_block(&readme_section("Rectifying your own rig"), "sh"));
    assert_eq!(one.iter().map(|c| c[1].as_str()).collect::<Vec<_>>(), ["rectify", "infer"], "{one:?}");
    for c in &one {
        run_in(&rig, &c[1..]);
    }
    let d = median(read_disparity(rect.join("disp.pfm")).unwrap().data);
    let z = median(read_disparity(rect.join("depth.pfm")).unwrap().data);
    assert!((d - d0).abs() < 0.03 * d0 && (z - z0).abs() < 0.03 * z0, "one pair: disparity {d} (plane {d0}), depth {z} (plane {z0})");
}

/// A Python without OpenCV is named, with the command that installs what it lacks; `smf train`
/// runs the teacher step (and so meets that Python) when a teacher map is missing.
#[test]
fn a_python_without_opencv_is_named_with_the_install_command() {
    let tmp = tempfile::tempdir().unwrap();
    let fake = tmp.path().join("python-without-cv2");
    std::fs::write(&fake, "#!/bin/sh\necho \"ModuleNotFoundError: No module named 'cv2'\" >&2\nexit 1\n").unwrap();
    std::fs::set_permissions(&fake, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let pair = small_pair();
    let root = tmp.path().join("pairs");
    for view in ["left", "right"] {
        std::fs::create_dir_all(root.join(view)).unwrap();
        std::fs::copy(if view == "left" { &pair.left } else { &pair.right }, root.join(view).join("a.png")).unwrap();
    }
    let cfg = tmp.path().join("mine.toml");
    std::fs::write(&cfg, "extends = \"default\"\n[finetune]\nteacher = { max_disp = 64 }\n[finetune.data]\nkind = \"folder\"\nroot = \"pairs\"\n[eval]\nenabled = false\n").unwrap();
    // `smf teacher`, and `smf train` finding the teacher's map missing, run the matcher with it
    for cmd in ["teacher", "train"] {
        let o = Command::new(BIN).args([cmd, "--config", s(&cfg), "--device", "cpu"]).env("SMF_PYTHON", &fake).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(s(&fake)) && err.contains("SMF_PYTHON") && err.contains("pip install opencv-python-headless numpy"), "{err}");
        assert_eq!(cmd == "train", err.contains("teacher: 1 classical map(s) the config needs are missing"), "{err}");
    }
}
