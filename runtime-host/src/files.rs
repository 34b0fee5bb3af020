//! Reading the user's files with a bound: only regular files (a FIFO can block forever, a device
//! such as `/dev/zero` never ends), and never more bytes than a stated limit, checked before the
//! bytes are read and again while they are.

use std::io::Read;
use std::path::Path;

/// The largest input tensor file (`run --input`: PGM, NPY, raw, DORY text), bytes.
pub const INPUT_FILE_LIMIT: u64 = 64 << 20;
/// The largest model file (ONNX, model.json, plan.json, a DORY bundle's file), bytes: ONNX's
/// own protobuf limit.
pub const MODEL_FILE_LIMIT: u64 = 2 << 30;
/// The largest image file of a replay folder and the largest UART capture, bytes.
pub const IMAGE_FILE_LIMIT: u64 = 256 << 20;

/// What a path names, in words, when it is not a regular file.
pub fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.is_dir() { "a folder" } else { "not a regular file" }
}

/// The bytes of the regular file `path`, at most `limit` of them; the error says why not (the
/// caller names the file).
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>, String> {
    let regular = |meta: &std::fs::Metadata| {
        if !meta.is_file() {
            return Err(format!("is {}, not a regular file: it is not read", kind_of(meta)));
        }
        if meta.len() > limit {
            return Err(format!("is {} B, more than the {limit} B this reads", meta.len()));
        }
        Ok(())
    };
    regular(&std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?)?;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    // The path may have been replaced between the two looks: the open file is what counts.
    let meta = file.metadata().map_err(|e| format!("cannot read: {e}"))?;
    regular(&meta)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(limit + 1).read_to_end(&mut bytes).map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(format!("grew past the {limit} B this reads while being read"));
    }
    Ok(bytes)
}

/// Opens the regular file `path` for streaming (see [`read_regular`]).
pub fn open_regular(path: &Path) -> Result<std::fs::File, String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err(format!("is {}, not a regular file: it is not read", kind_of(&meta)));
    }
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err(format!("is {}, not a regular file: it is not read", kind_of(&meta)));
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_long_files_are_refused() {
        #[cfg(unix)]
        assert!(read_regular(Path::new("/dev/zero"), 10).unwrap_err().contains("character device"));
        assert!(read_regular(&std::env::temp_dir(), 10).unwrap_err().contains("a folder"));
        let f = std::env::temp_dir().join(format!("frontnet-files-{}", std::process::id()));
        std::fs::write(&f, [7u8; 20]).unwrap();
        assert!(read_regular(&f, 19).unwrap_err().contains("20 B, more than the 19 B"));
        assert_eq!(read_regular(&f, 20).unwrap(), vec![7u8; 20]);
        let _ = std::fs::remove_file(&f);
    }
}
