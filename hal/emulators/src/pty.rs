//! Where an emulator presents itself: a pseudo-terminal pair, and a symbolic link to it that
//! goes away with the emulator.

use std::io;
use std::path::{Path, PathBuf};

use serialport::{SerialPort, TTYPort};

/// A pseudo-terminal pair: the master for the emulator, the slave's path for the host. Keep
/// the slave open too: a pty hangs up when its last slave closes, and the host may come and
/// go.
#[derive(Debug)]
pub struct Pty {
    /// The emulator's end (non-blocking reads).
    pub master: TTYPort,
    /// The host's end, held open.
    pub slave: TTYPort,
    /// The host's device path.
    pub name: String,
}

impl Pty {
    /// A new pair.
    ///
    /// # Errors
    /// The pair cannot be created or configured.
    pub fn new() -> io::Result<Self> {
        let (mut master, slave) = TTYPort::pair()
            .map_err(|e| io::Error::other(format!("cannot create a pseudo-terminal: {e}")))?;
        master
            .set_timeout(std::time::Duration::ZERO)
            .map_err(|e| io::Error::other(format!("cannot configure the pseudo-terminal: {e}")))?;
        let name = slave
            .name()
            .ok_or_else(|| io::Error::other("the pseudo-terminal has no name"))?;
        Ok(Self {
            master,
            slave,
            name,
        })
    }
}

/// Why a link could not be made.
#[derive(Debug)]
pub enum LinkError {
    /// Something that is not a symbolic link is in the way: it is never replaced.
    NotALink(PathBuf),
    /// The file system refused.
    Io(PathBuf, io::Error),
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkError::NotALink(p) => write!(
                f,
                "{}: exists and is not a symbolic link; refusing to replace it",
                p.display()
            ),
            LinkError::Io(p, e) => write!(f, "{}: cannot create the link: {e}", p.display()),
        }
    }
}

impl std::error::Error for LinkError {}

/// A symbolic link this program made, removed again when dropped (if it still points where it
/// was made to).
#[derive(Debug)]
pub struct OwnedLink {
    path: PathBuf,
    target: PathBuf,
}

impl OwnedLink {
    /// Makes `path` a link to `target`, replacing only a symbolic link already there.
    ///
    /// # Errors
    /// [`LinkError::NotALink`] when a file that is not a link is in the way, else what the
    /// file system said.
    pub fn create(path: &Path, target: &str) -> Result<Self, LinkError> {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_symlink() => {
                std::fs::remove_file(path).map_err(|e| LinkError::Io(path.to_path_buf(), e))?;
            }
            Ok(_) => return Err(LinkError::NotALink(path.to_path_buf())),
            Err(_) => {}
        }
        std::os::unix::fs::symlink(target, path)
            .map_err(|e| LinkError::Io(path.to_path_buf(), e))?;
        Ok(Self {
            path: path.to_path_buf(),
            target: PathBuf::from(target),
        })
    }

    /// Where the link is.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OwnedLink {
    fn drop(&mut self) {
        if std::fs::read_link(&self.path).is_ok_and(|t| t == self.target) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}
