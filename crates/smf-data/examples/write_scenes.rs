//! Write every sample of a dataset table of a training config (e.g. the pre-training's held-out
//! synthetic scenes, `[eval.data]` of configs/train/pretrain_dinov2_vit_s_stage3.toml) as
//! Middlebury-style scene folders (`scene_<i>/im0.png`, `im1.png`, `disp0GT.pfm`, `calib.txt`
//! with `ndisp` = the scene's largest disparity rounded up to 16, focal = width, baseline 1), so file-based tools — OpenCV's
//! SGBM teacher, `smf eval --dataset middlebury`, guided inference with SGBM hints — run on them.
//!
//! `cargo run --release -p smf-data --example write_scenes -- CONFIG.toml eval.data OUT_DIR`

use smf_data::formats::{write_disparity, write_png8};
use smf_data::spec::DataSpec;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, table, out] = args.as_slice() else {
        return Err("usage: write_scenes CONFIG.toml TABLE (e.g. eval.data) OUT_DIR".into());
    };
    let text = std::fs::read_to_string(config).map_err(|e| format!("{config}: {e}"))?;
    let mut value: toml::Value = text.parse().map_err(|e| format!("{config}: {e}"))?;
    for key in table.split('.') {
        value = value.get(key).cloned().ok_or_else(|| format!("{config}: no table [{table}]"))?;
    }
    let spec: DataSpec = value.try_into().map_err(|e| format!("{config} [{table}]: {e}"))?;
    // the table's relative paths (textures, roots) are relative to the config's folder
    let out = std::path::absolute(out)?;
    if let Some(dir) = std::path::Path::new(config).parent().filter(|d| !d.as_os_str().is_empty()) {
        std::env::set_current_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let data = spec.open()?;
    for i in 0..data.len() {
        let s = data.get(i)?;
        let gt = s.disparity.as_ref().ok_or_else(|| format!("sample {i} has no ground truth"))?;
        let dir = out.join(format!("scene_{i}"));
        std::fs::create_dir_all(&dir)?;
        write_png8(dir.join("im0.png"), &s.left)?;
        write_png8(dir.join("im1.png"), &s.right)?;
        write_disparity(dir.join("disp0GT.pfm"), gt)?;
        let top = gt.data.iter().copied().filter(|d| d.is_finite()).fold(0f32, f32::max);
        let ndisp = ((top / 16.0).ceil() as usize * 16).max(16);
        let (w, h) = (s.left.width, s.left.height);
        let cam = format!("[{w} 0 {} ; 0 {w} {} ; 0 0 1]", w / 2, h / 2);
        std::fs::write(dir.join("calib.txt"), format!("cam0={cam}\ncam1={cam}\ndoffs=0\nbaseline=1\nwidth={w}\nheight={h}\nndisp={ndisp}\n"))?;
    }
    println!("wrote {} scenes under {}", data.len(), out.display());
    Ok(())
}
