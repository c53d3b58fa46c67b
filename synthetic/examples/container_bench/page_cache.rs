//! The page cache state of a file: dropping its pages and counting those resident. Both run standard
//! tools (coreutils `dd`, util-linux `fincore`) and need no privileges.

use std::{path::Path, process::Command};

use crate::AnyResult;

/// Asks the kernel to drop `file`'s clean pages from the page cache (`dd iflag=nocache`, that is
/// `posix_fadvise(DONTNEED)`). Pages that a process has mapped stay.
pub(crate) fn drop(file: &Path) -> AnyResult<()> {
    let mut arg = std::ffi::OsString::from("if=");
    arg.push(file);
    let status = Command::new("dd").arg(arg).args(["iflag=nocache", "count=0", "status=none"]).status()?;
    if !status.success() {
        return Err(format!("dd iflag=nocache on {} failed", file.display()).into());
    }
    Ok(())
}

/// Bytes of `file` in the page cache, `None` when `fincore` is not installed.
pub(crate) fn resident_bytes(file: &Path) -> Option<u64> {
    let out = Command::new("fincore")
        .args(["--bytes", "--noheadings", "--output", "RES"])
        .arg(file)
        .output()
        .ok()?;
    String::from_utf8(out.stdout).ok()?.trim().parse().ok()
}
