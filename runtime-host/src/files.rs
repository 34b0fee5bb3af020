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

/// Why a file was not read (the caller names the file).
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("is {kind}, not a regular file: it is not read")]
    NotRegular { kind: &'static str },
    #[error("is {bytes} B, more than the {limit} B this reads")]
    TooLarge { bytes: u64, limit: u64 },
    #[error("grew past the {limit} B this reads while being read")]
    Grew { limit: u64 },
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
}

impl From<FileError> for String {
    fn from(e: FileError) -> String {
        e.to_string()
    }
}

/// `meta` is a regular file's.
fn regular(meta: &std::fs::Metadata) -> Result<(), FileError> {
    if meta.is_file() { Ok(()) } else { Err(FileError::NotRegular { kind: kind_of(meta) }) }
}

/// The bytes of the regular file `path`, at most `limit` of them.
pub fn read_regular(path: &Path, limit: u64) -> Result<Vec<u8>, FileError> {
    let bounded = |meta: &std::fs::Metadata| {
        regular(meta)?;
        if meta.len() > limit {
            return Err(FileError::TooLarge { bytes: meta.len(), limit });
        }
        Ok(())
    };
    bounded(&std::fs::metadata(path)?)?;
    let file = std::fs::File::open(path)?;
    // The path may have been replaced between the two looks: the open file is what counts.
    let meta = file.metadata()?;
    bounded(&meta)?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(FileError::Grew { limit });
    }
    Ok(bytes)
}

/// Opens the regular file `path` for streaming (see [`read_regular`]).
pub fn open_regular(path: &Path) -> Result<std::fs::File, FileError> {
    regular(&std::fs::metadata(path)?)?;
    let file = std::fs::File::open(path)?;
    regular(&file.metadata()?)?;
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_long_files_are_refused() {
        #[cfg(unix)]
        assert!(read_regular(Path::new("/dev/zero"), 10).unwrap_err().to_string().contains("character device"));
        assert!(read_regular(&std::env::temp_dir(), 10).unwrap_err().to_string().contains("a folder"));
        let f = std::env::temp_dir().join(format!("frontnet-files-{}", std::process::id()));
        std::fs::write(&f, [7u8; 20]).unwrap();
        assert!(read_regular(&f, 19).unwrap_err().to_string().contains("20 B, more than the 19 B"));
        assert_eq!(read_regular(&f, 20).unwrap(), vec![7u8; 20]);
        let _ = std::fs::remove_file(&f);
    }
}
