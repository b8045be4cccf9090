//! NPZ members and NPY arrays for the evaluator (the NPY parser is [`crate::npy`]). NPZ archives
//! must be stored uncompressed (what `np.savez` writes); `np.savez_compressed` is rejected with a
//! clear message.

use std::path::Path;

use crate::{Error, Result};

pub use crate::npy::{parse_npy, read_npy, NpyArray};

fn bad(what: &str, msg: impl std::fmt::Display) -> Error {
    Error::Format {
        path: what.to_string(),
        msg: msg.to_string(),
    }
}

/// Write a C-order `<f4` NPY of `shape` (used by tests and by `eval` outputs).
pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    crate::outputs::write_npy(path, &huprior3r_core::HostTensor::new(shape, data.to_vec())?)
}

/// Read one member `<name>.npy` of an uncompressed NPZ (zip) archive.
pub fn read_npz_member(path: &Path, name: &str) -> Result<NpyArray> {
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_ARRAY_FILE_BYTES, "NPZ archive")?;
    parse_npz_member(&bytes, &path.display().to_string(), name)
}

/// [`read_npz_member`] on the archive's bytes; `what` names the archive in errors.
pub fn parse_npz_member(bytes: &[u8], what: &str, name: &str) -> Result<NpyArray> {
    let what = what.to_string();
    let want = format!("{name}.npy");
    let mut names = Vec::new();
    let mut p = 0usize;
    while p + 30 <= bytes.len() && bytes[p..p + 4] == [0x50, 0x4b, 0x03, 0x04] {
        let u16_at = |o: usize| u16::from_le_bytes([bytes[p + o], bytes[p + o + 1]]) as usize;
        let u32_at = |o: usize| {
            u32::from_le_bytes([bytes[p + o], bytes[p + o + 1], bytes[p + o + 2], bytes[p + o + 3]]) as usize
        };
        let flags = u16_at(6);
        let method = u16_at(8);
        let mut csize = u32_at(18);
        let nlen = u16_at(26);
        let elen = u16_at(28);
        let fname_end = p + 30 + nlen;
        if fname_end > bytes.len() {
            break;
        }
        let fname = String::from_utf8_lossy(&bytes[p + 30..fname_end]).to_string();
        let data0 = fname_end + elen;
        // zip64 extra field: sizes live there when the 32-bit fields are 0xffffffff
        if csize == 0xffff_ffff {
            let mut e = fname_end;
            // a cut-off extra field ends the walk (the member is then reported missing or cut)
            while e + 4 <= (fname_end + elen).min(bytes.len()) {
                let id = u16::from_le_bytes([bytes[e], bytes[e + 1]]);
                let sz = u16::from_le_bytes([bytes[e + 2], bytes[e + 3]]) as usize;
                if id == 1 && sz >= 16 {
                    let v = bytes
                        .get(e + 12..e + 20)
                        .and_then(|b| <[u8; 8]>::try_from(b).ok())
                        .unwrap_or([0; 8]);
                    csize = usize::try_from(u64::from_le_bytes(v)).unwrap_or(usize::MAX);
                }
                e += 4 + sz;
            }
        }
        if flags & 8 != 0 && method != 0 {
            return Err(bad(
                &what,
                "NPZ uses streamed compressed entries; re-save with np.savez (uncompressed)",
            ));
        }
        if data0 > bytes.len() {
            break;
        }
        if fname == want {
            if method != 0 {
                return Err(bad(
                    &what,
                    format!("member {want} is compressed (np.savez_compressed); re-save it with np.savez"),
                ));
            }
            let end = data0.saturating_add(csize).min(bytes.len());
            return parse_npy(&bytes[data0..end], &format!("{what}:{want}"));
        }
        names.push(fname);
        p = data0.saturating_add(csize);
    }
    if names.is_empty() {
        return Err(bad(
            &what,
            format!("not a readable NPZ archive (no zip member found; looking for `{want}`)"),
        ));
    }
    Err(bad(
        &what,
        format!("NPZ has no member `{want}` (members: {})", names.join(", ")),
    ))
}
