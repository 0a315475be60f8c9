//! The tar archive format (POSIX ustar), as synth writes and reads it for webdataset shards.
//!
//! Written archives are deterministic: members in the order given, every header with mode
//! `0644`, uid and gid 0, empty user and group names, mtime [`MTIME`], type regular file, and
//! the archive closed by two zero blocks (no padding to a 10 KiB record: readers such as
//! Python's `tarfile` and GNU tar accept it). So the same members give the same bytes on any
//! machine. The reader lists the members of such an archive (and of any ustar archive of
//! regular files) with their data's offsets, checking every header's checksum.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Bytes of a header and the unit data is padded to.
pub const BLOCK_BYTES: usize = 512;
/// What closes an archive: two zero blocks.
pub const END_OF_ARCHIVE: [u8; 2 * BLOCK_BYTES] = [0; 2 * BLOCK_BYTES];
/// The modification time written in every header, seconds since 1970 (so a member's bytes
/// never depend on when it was written).
pub const MTIME: u64 = 0;
/// The permission bits written in every header.
const MODE: u64 = 0o644;
/// Longest member name the `name` field holds (synth's names are short; no `prefix` split).
pub const MAX_NAME_BYTES: usize = 100;
/// Largest member the 11 octal digits of the `size` field hold.
pub const MAX_MEMBER_BYTES: u64 = 0o777_7777_7777;

/// Why a member could not be written or an archive read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TarError {
    /// A member name does not fit a ustar header or is not plain ASCII.
    #[error("tar member '{name}': names must be 1 to {MAX_NAME_BYTES} ASCII bytes")]
    BadName {
        /// The name.
        name: String,
    },
    /// A member is larger than a ustar header can say.
    #[error("tar member '{name}': {bytes} bytes is more than a ustar member holds")]
    TooLarge {
        /// The name.
        name: String,
        /// Its size.
        bytes: u64,
    },
    /// The archive could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The archive.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The archive is not a well-formed ustar archive.
    #[error("{path}: not a complete tar archive: {problem} at byte {offset}")]
    Corrupt {
        /// The archive.
        path: PathBuf,
        /// Where the problem was found.
        offset: u64,
        /// What is wrong.
        problem: String,
    },
}

/// Writes `value` as zero-padded octal in `field`, the last byte NUL.
fn octal(field: &mut [u8], value: u64) {
    let digits = field.len() - 1;
    let text = format!("{value:0digits$o}");
    field[..digits].copy_from_slice(text.as_bytes());
    field[digits] = 0;
}

/// Bytes of padding after `size` data bytes.
fn padding(size: u64) -> usize {
    (BLOCK_BYTES - (size % BLOCK_BYTES as u64) as usize) % BLOCK_BYTES
}

/// The header of a regular-file member.
fn header(name: &str, size: u64) -> Result<[u8; BLOCK_BYTES], TarError> {
    if name.is_empty() || name.len() > MAX_NAME_BYTES || !name.is_ascii() || name.contains('\0') {
        return Err(TarError::BadName { name: name.into() });
    }
    if size > MAX_MEMBER_BYTES {
        return Err(TarError::TooLarge {
            name: name.into(),
            bytes: size,
        });
    }
    let mut h = [0u8; BLOCK_BYTES];
    h[..name.len()].copy_from_slice(name.as_bytes());
    octal(&mut h[100..108], MODE);
    octal(&mut h[108..116], 0);
    octal(&mut h[116..124], 0);
    octal(&mut h[124..136], size);
    octal(&mut h[136..148], MTIME);
    h[156] = b'0';
    h[257..263].copy_from_slice(b"ustar\0");
    h[263..265].copy_from_slice(b"00");
    // The checksum is summed with its own field as spaces.
    h[148..156].copy_from_slice(b"        ");
    let sum: u64 = h.iter().map(|&b| u64::from(b)).sum();
    octal(&mut h[148..155], sum);
    h[155] = b' ';
    Ok(h)
}

/// Appends one regular-file member (header, data, padding) to `archive`.
pub fn append_member(archive: &mut Vec<u8>, name: &str, data: &[u8]) -> Result<(), TarError> {
    archive.extend_from_slice(&header(name, data.len() as u64)?);
    archive.extend_from_slice(data);
    archive.resize(archive.len() + padding(data.len() as u64), 0);
    Ok(())
}

/// One member of an archive as [`list_members`] found it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemberEntry {
    /// The member's name.
    pub name: String,
    /// Byte offset of its data in the archive.
    pub offset: u64,
    /// Its size in bytes.
    pub size: u64,
}

/// Parses an octal field (digits, optionally led by spaces and ended by NUL or space).
fn parse_octal(field: &[u8]) -> Option<u64> {
    let text = std::str::from_utf8(field).ok()?;
    let text = text.trim_matches(|c: char| c == '\0' || c == ' ');
    if text.is_empty() {
        return Some(0);
    }
    u64::from_str_radix(text, 8).ok()
}

/// Lists the members of the archive `reader` reads (`path` names it in errors), reading only
/// the headers: every header's checksum is checked, every member must be a regular file and
/// the archive must end with a zero block before its data ends. Returns the members in order
/// and the archive's length up to and including its end blocks.
pub fn list_members(
    path: &Path,
    mut reader: impl Read + Seek,
) -> Result<(Vec<MemberEntry>, u64), TarError> {
    let io = |source| TarError::Io {
        path: path.to_owned(),
        source,
    };
    let corrupt = |offset: u64, problem: &str| TarError::Corrupt {
        path: path.to_owned(),
        offset,
        problem: problem.to_owned(),
    };
    let length = reader.seek(SeekFrom::End(0)).map_err(io)?;
    reader.seek(SeekFrom::Start(0)).map_err(io)?;
    let mut members = Vec::new();
    let mut offset = 0u64;
    let mut block = [0u8; BLOCK_BYTES];
    loop {
        if offset + BLOCK_BYTES as u64 > length {
            return Err(corrupt(offset, "the archive ends without its end blocks"));
        }
        reader.read_exact(&mut block).map_err(io)?;
        if block.iter().all(|&b| b == 0) {
            let end = offset + END_OF_ARCHIVE.len() as u64;
            if end > length {
                return Err(corrupt(offset, "the archive ends after one end block"));
            }
            return Ok((members, end));
        }
        let stored =
            parse_octal(&block[148..156]).ok_or_else(|| corrupt(offset, "bad checksum field"))?;
        let sum: u64 = block
            .iter()
            .enumerate()
            .map(|(k, &b)| {
                if (148..156).contains(&k) {
                    u64::from(b' ')
                } else {
                    u64::from(b)
                }
            })
            .sum();
        if sum != stored {
            return Err(corrupt(offset, "header checksum mismatch"));
        }
        if !matches!(block[156], b'0' | 0) {
            return Err(corrupt(offset, "a member that is not a regular file"));
        }
        let size =
            parse_octal(&block[124..136]).ok_or_else(|| corrupt(offset, "bad size field"))?;
        let field = |range: std::ops::Range<usize>| {
            let bytes = &block[range];
            let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
            String::from_utf8_lossy(&bytes[..len]).into_owned()
        };
        let (name, prefix) = (field(0..100), field(345..500));
        let name = if prefix.is_empty() {
            name
        } else {
            format!("{prefix}/{name}")
        };
        let data = offset + BLOCK_BYTES as u64;
        let next = data + size + padding(size) as u64;
        if next > length {
            return Err(corrupt(offset, "a member's data is cut short"));
        }
        members.push(MemberEntry {
            name,
            offset: data,
            size,
        });
        reader.seek(SeekFrom::Start(next)).map_err(io)?;
        offset = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn archive(members: &[(&str, &[u8])]) -> Vec<u8> {
        let mut bytes = Vec::new();
        for (name, data) in members {
            append_member(&mut bytes, name, data).expect("member");
        }
        bytes.extend_from_slice(&END_OF_ARCHIVE);
        bytes
    }

    #[test]
    fn members_read_back_with_their_offsets_and_blocks_align() {
        let data: Vec<u8> = (0..1300u32).map(|i| (i % 251) as u8).collect();
        let bytes = archive(&[
            ("000000.rgb.png", &data[..]),
            ("000000.json", &b"{}\n"[..]),
            ("e", &b""[..]),
        ]);
        // Headers of 512, data padded to 512: 512 + 1536, 512 + 512, 512 + 0, end 1024.
        assert_eq!(bytes.len(), 2048 + 1024 + 512 + 1024);
        let (members, end) =
            list_members(Path::new("t.tar"), std::io::Cursor::new(&bytes)).expect("list");
        assert_eq!(end, bytes.len() as u64);
        let names: Vec<&str> = members.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["000000.rgb.png", "000000.json", "e"]);
        let first = &members[0];
        let range = first.offset as usize..(first.offset + first.size) as usize;
        assert_eq!(&bytes[range], &data[..]);
        assert_eq!(members[1].offset, 2048 + 512);
    }

    #[test]
    fn headers_are_ustar_with_fixed_fields() {
        let bytes = archive(&[("a.txt", &b"hi"[..])]);
        assert_eq!(&bytes[257..263], b"ustar\0");
        assert_eq!(&bytes[100..108], b"0000644\0");
        assert_eq!(&bytes[124..136], b"00000000002\0");
        assert_eq!(&bytes[136..148], b"00000000000\0");
        // Same members, same bytes.
        assert_eq!(bytes, archive(&[("a.txt", &b"hi"[..])]));
    }

    #[test]
    fn cut_or_damaged_archives_are_refused() {
        let bytes = archive(&[("a.txt", &[7u8; 700][..])]);
        let list = |b: &[u8]| list_members(Path::new("t.tar"), std::io::Cursor::new(b.to_vec()));
        for cut in [0, 100, 512, 1024, 1536, bytes.len() - 512] {
            let err = list(&bytes[..cut]).expect_err("cut");
            assert!(matches!(err, TarError::Corrupt { .. }), "{cut}: {err}");
        }
        let mut damaged = bytes.clone();
        damaged[3] ^= 1;
        let err = list(&damaged).expect_err("checksum").to_string();
        assert!(err.contains("checksum"), "{err}");
    }

    #[test]
    fn bad_names_are_refused() {
        let mut bytes = Vec::new();
        let long = "x".repeat(101);
        for name in ["", "é", long.as_str()] {
            let err = append_member(&mut bytes, name, b"").expect_err(name);
            assert!(matches!(err, TarError::BadName { .. }));
        }
        assert!(bytes.is_empty());
    }
}
