//! OpenEXR float disparity through the `exr` crate: one channel (`Y`, else `R`, else the
//! only one), f16/f32/u32 samples read as f32; written as a single f32 `Y` channel.

use crate::formats::{check_len, with_inf_holes};
use crate::DisparityMap;
use exr::prelude::*;
use smf_core::{Error, Result};
use std::path::Path;

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::invalid(path.display().to_string(), message.into())
}

/// The most pixels a layer may have (16384², far above any stereo pair).
const MAX_PIXELS: usize = 1 << 28;

/// Refuse, from the header alone, a layer whose data window is too large to hold: the `exr`
/// crate allocates each channel's samples before reading them, and a corrupt window of
/// 16777216 × 16777223 pixels made it abort the process on a petabyte allocation.
fn check_sizes(path: &Path) -> Result<()> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| bad(path, format!("cannot read EXR header: {e}")))?;
    for header in meta.headers.iter() {
        let size = header.layer_size;
        if size.width().checked_mul(size.height()).is_none_or(|n| n > MAX_PIXELS) {
            return Err(bad(path, format!("EXR data window of {} x {} pixels is larger than the {MAX_PIXELS} this reader accepts (corrupt header?)", size.width(), size.height())));
        }
    }
    Ok(())
}

/// Read the disparity channel of an EXR's first layer (non-finite = invalid).
pub fn read_exr(path: impl AsRef<Path>) -> Result<DisparityMap> {
    let path = path.as_ref();
    if !path.is_file() {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")));
    }
    check_sizes(path)?;
    // the exr crate asserts on some corrupt tiled files (a fuzzed chunk of the wrong level):
    // decoded on this thread (no worker pool), and such a panic is an error naming the file
    let decode = || read().no_deep_data().largest_resolution_level().all_channels().first_valid_layer().all_attributes().non_parallel().from_file(path);
    let image = smf_core::panic::catch_quietly(decode)
        .map_err(|p| bad(path, format!("cannot read EXR: the decoder failed on a corrupt file ({p})")))?
        .map_err(|e| bad(path, format!("cannot read EXR: {e}")))?;
    let layer = image.layer_data;
    let channels = &layer.channel_data.list;
    let pick = |name: &str| channels.iter().find(|c| c.name.eq(name));
    let channel = match (pick("Y"), pick("R"), channels.len()) {
        (Some(c), _, _) | (None, Some(c), _) => c,
        (None, None, 1) => &channels[0],
        _ => return Err(bad(path, format!("no Y or R channel among {} channels", channels.len()))),
    };
    let data: Vec<f32> = channel.sample_data.values_as_f32().collect();
    let (width, height) = (layer.size.width(), layer.size.height());
    check_len(path, width, height, 1, data.len())?;
    Ok(DisparityMap::from_values(width, height, data))
}

/// Write a disparity map as a one-channel (`Y`, f32) EXR, +inf where invalid.
pub fn write_exr(path: impl AsRef<Path>, disp: &DisparityMap) -> Result<()> {
    let path = path.as_ref();
    check_len(path, disp.width, disp.height, 1, disp.data.len())?;
    let channel = AnyChannel::new("Y", FlatSamples::F32(with_inf_holes(disp)));
    let channels = AnyChannels::sort(SmallVec::from_vec(vec![channel]));
    let image = exr::prelude::Image::from_channels((disp.width, disp.height), channels);
    // encode in memory, then the crash-safe write (flushed, fsynced, every error checked)
    let mut bytes = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut bytes).map_err(|e| bad(path, format!("cannot encode EXR: {e}")))?;
    smf_core::fs::atomic_write(path, bytes.get_ref())
}
