//! The example binary, built from smf-stereo alone, reads the real Motorcycle PNGs with the
//! shipped checkpoint and writes a PFM equal to the library's own prediction.

fn read_pfm(path: &std::path::Path) -> (usize, usize, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let mut header = bytes.split(|b| *b == b'\n');
    assert_eq!(header.next().unwrap(), b"Pf");
    let dims: Vec<usize> = std::str::from_utf8(header.next().unwrap()).unwrap().split_whitespace().map(|v| v.parse().unwrap()).collect();
    let (w, h) = (dims[0], dims[1]);
    let body = &bytes[bytes.len() - w * h * 4..];
    let rows: Vec<Vec<f32>> = body.chunks(w * 4).map(|r| r.chunks(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()).collect();
    (w, h, rows.into_iter().rev().flatten().collect())
}

#[test]
fn the_example_predicts_motorcycle_like_the_library() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (ck, left, right) = (root.join("weights/dinov2_vit_s_synthetic.safetensors"), root.join("data/motorcycle/im0.png"), root.join("data/motorcycle/im1.png"));
    let out = std::env::temp_dir().join(format!("smf_example_{}.pfm", std::process::id()));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_predict")).args([&ck, &left, &right, &out]).arg("cpu").status().unwrap();
    assert!(status.success());
    let (w, h, got) = read_pfm(&out);
    assert_eq!((w, h), (741, 500));
    let p = smf_stereo::Predictor::from_checkpoint(&ck, smf_stereo::Device::Cpu).unwrap();
    let (l, r) = (image::open(&left).unwrap().to_rgb8(), image::open(&right).unwrap().to_rgb8());
    assert_eq!(got, p.predict_image(&l, &r).unwrap());
    assert!(got.iter().all(|d| d.is_finite() && *d >= 0.0));
    let err = std::process::Command::new(env!("CARGO_BIN_EXE_predict")).args([&ck, &left]).output().unwrap();
    assert!(!err.status.success() && String::from_utf8_lossy(&err.stderr).contains("usage"));
    std::fs::remove_file(out).ok();
}
