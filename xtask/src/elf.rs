//! The one ELF edit `cargo xtask device-pack` needs: replace a binary's `DT_RUNPATH` (or
//! `DT_RPATH`) string in place, so that a staged binary keeps no path of the build machine and
//! finds libtorch only through `LD_LIBRARY_PATH`. The new string must not be longer than the old
//! one; the rest of the old one is filled with NULs. 64-bit little-endian ELF only (x86-64,
//! aarch64 Linux), which is what every target of this project is.

use anyhow::{bail, ensure, Context, Result};

const PT_LOAD: u32 = 1;
const PT_DYNAMIC: u32 = 2;
const DT_NULL: u64 = 0;
const DT_STRTAB: u64 = 5;
const DT_RPATH: u64 = 15;
const DT_RUNPATH: u64 = 29;

fn u16_at(b: &[u8], off: usize) -> Result<u16> {
    let s = b.get(off..off + 2).context("truncated ELF file")?;
    Ok(u16::from_le_bytes([s[0], s[1]]))
}

fn u32_at(b: &[u8], off: usize) -> Result<u32> {
    let s = b.get(off..off + 4).context("truncated ELF file")?;
    Ok(u32::from_le_bytes(s.try_into()?))
}

fn u64_at(b: &[u8], off: usize) -> Result<u64> {
    let s = b.get(off..off + 8).context("truncated ELF file")?;
    Ok(u64::from_le_bytes(s.try_into()?))
}

struct Segment {
    kind: u32,
    offset: u64,
    vaddr: u64,
    filesz: u64,
}

fn segments(b: &[u8]) -> Result<Vec<Segment>> {
    ensure!(b.len() >= 64 && &b[..4] == b"\x7fELF", "not an ELF file");
    ensure!(b[4] == 2 && b[5] == 1, "only 64-bit little-endian ELF files are supported");
    let (phoff, phentsize, phnum) = (u64_at(b, 0x20)? as usize, u16_at(b, 0x36)? as usize, u16_at(b, 0x38)? as usize);
    (0..phnum)
        .map(|i| {
            let p = phoff + i * phentsize;
            Ok(Segment { kind: u32_at(b, p)?, offset: u64_at(b, p + 8)?, vaddr: u64_at(b, p + 16)?, filesz: u64_at(b, p + 32)? })
        })
        .collect()
}

/// The file offset of virtual address `addr` (inside a loaded segment).
fn file_offset(segs: &[Segment], addr: u64) -> Result<usize> {
    segs.iter()
        .find(|s| s.kind == PT_LOAD && s.vaddr <= addr && addr < s.vaddr + s.filesz)
        .map(|s| (addr - s.vaddr + s.offset) as usize)
        .with_context(|| format!("address {addr:#x} is in no loaded segment"))
}

/// Where the run path string lies in the file (`start..end`, without its NUL) and its text;
/// `None` when the binary has neither `DT_RUNPATH` nor `DT_RPATH`.
pub fn run_path(b: &[u8]) -> Result<Option<(usize, usize, String)>> {
    let segs = segments(b)?;
    let Some(dynamic) = segs.iter().find(|s| s.kind == PT_DYNAMIC) else { return Ok(None) };
    let (mut strtab, mut path) = (None, None);
    let mut at = dynamic.offset as usize;
    let end = at + dynamic.filesz as usize;
    while at + 16 <= end {
        let (tag, val) = (u64_at(b, at)?, u64_at(b, at + 8)?);
        match tag {
            DT_NULL => break,
            DT_STRTAB => strtab = Some(val),
            DT_RUNPATH | DT_RPATH => path = Some(val),
            _ => {}
        }
        at += 16;
    }
    let (Some(strtab), Some(path)) = (strtab, path) else { return Ok(None) };
    let start = file_offset(&segs, strtab)? + path as usize;
    let len = b.get(start..).context("run path outside the file")?.iter().position(|&c| c == 0).context("unterminated run path")?;
    let text = String::from_utf8(b[start..start + len].to_vec()).context("run path is not UTF-8")?;
    Ok(Some((start, start + len, text)))
}

/// Replace the run path of the ELF image `b` by `new` (at most as long as the old one).
/// Returns the old run path, or `None` (nothing changed) when there is none.
pub fn set_run_path(b: &mut [u8], new: &str) -> Result<Option<String>> {
    let Some((start, end, old)) = run_path(b)? else { return Ok(None) };
    if new.len() > end - start {
        bail!("the new run path {new:?} is longer than the old one {old:?}");
    }
    if new.as_bytes().contains(&0) {
        bail!("a run path cannot contain NUL");
    }
    b[start..start + new.len()].copy_from_slice(new.as_bytes());
    b[start + new.len()..end].fill(0);
    Ok(Some(old))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal ELF64 image: one PT_LOAD covering the file, a PT_DYNAMIC with STRTAB and RUNPATH.
    fn image(path: &str) -> Vec<u8> {
        let mut b = vec![0u8; 0x200];
        b[..4].copy_from_slice(b"\x7fELF");
        (b[4], b[5]) = (2, 1);
        b[0x20..0x28].copy_from_slice(&0x40u64.to_le_bytes());
        b[0x36..0x38].copy_from_slice(&56u16.to_le_bytes());
        b[0x38..0x3a].copy_from_slice(&2u16.to_le_bytes());
        let ph = |b: &mut Vec<u8>, at: usize, kind: u32, off: u64, vaddr: u64, size: u64| {
            b[at..at + 4].copy_from_slice(&kind.to_le_bytes());
            b[at + 8..at + 16].copy_from_slice(&off.to_le_bytes());
            b[at + 16..at + 24].copy_from_slice(&vaddr.to_le_bytes());
            b[at + 32..at + 40].copy_from_slice(&size.to_le_bytes());
        };
        ph(&mut b, 0x40, PT_LOAD, 0, 0x1000, 0x200);
        ph(&mut b, 0x78, PT_DYNAMIC, 0x100, 0x1100, 48);
        let dynamic = [(DT_STRTAB, 0x1180u64), (DT_RUNPATH, 1), (DT_NULL, 0)];
        for (i, (tag, val)) in dynamic.iter().enumerate() {
            b[0x100 + 16 * i..0x108 + 16 * i].copy_from_slice(&tag.to_le_bytes());
            b[0x108 + 16 * i..0x110 + 16 * i].copy_from_slice(&val.to_le_bytes());
        }
        // strtab at file offset 0x180: "\0<path>\0libc.so.6\0"
        let strtab = format!("\0{path}\0libc.so.6\0");
        b[0x180..0x180 + strtab.len()].copy_from_slice(strtab.as_bytes());
        b
    }

    #[test]
    fn rewrites_the_run_path_in_place_and_leaves_the_rest() {
        let mut b = image("/build/.libtorch/lib");
        let before = b.clone();
        assert_eq!(run_path(&b).unwrap().map(|r| r.2).as_deref(), Some("/build/.libtorch/lib"));
        assert_eq!(set_run_path(&mut b, "$ORIGIN").unwrap().as_deref(), Some("/build/.libtorch/lib"));
        assert_eq!(run_path(&b).unwrap().map(|r| r.2).as_deref(), Some("$ORIGIN"));
        let changed: Vec<usize> = (0..b.len()).filter(|&i| b[i] != before[i]).collect();
        assert!(changed.iter().all(|&i| (0x181..0x181 + 20).contains(&i)), "{changed:?}");
        assert_eq!(&b[0x181 + 21..0x181 + 30], b"libc.so.6");
    }

    #[test]
    fn refuses_a_longer_path_and_non_elf_input() {
        let mut b = image("/a/b");
        let err = set_run_path(&mut b, "/a/much/longer/path").unwrap_err().to_string();
        assert!(err.contains("longer"), "{err}");
        assert!(set_run_path(&mut b"#!/bin/sh\n".repeat(8), "x").unwrap_err().to_string().contains("not an ELF"));
    }
}
