//! Reading and writing float64 arrays in NumPy's `.npy` / `.npz` formats (via `npyz`),
//! so a Python user can write a model with `numpy.savez`.

use std::path::Path;

use npyz::WriterBuilder;

use crate::error::{Error, Result};

/// A float64 array read from disk: its shape and its values in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f64>,
}

fn to_array<R: std::io::Read>(npy: npyz::NpyFile<R>, place: &str) -> Result<Array> {
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let order = npy.order();
    let dtype = npy.dtype();
    let data: Vec<f64> = npy.into_vec::<f64>().map_err(|e| {
        Error::input(
            place,
            format!(
                "must be a float64 array (found dtype {}): {e}",
                dtype.descr()
            ),
        )
    })?;
    let data = if order == npyz::Order::Fortran && shape.len() == 2 {
        // Column-major on disk: transpose into row-major.
        let (r, c) = (shape[0], shape[1]);
        let mut out = vec![0.0; data.len()];
        for i in 0..r {
            for j in 0..c {
                out[i * c + j] = data[j * r + i];
            }
        }
        out
    } else if order == npyz::Order::Fortran && shape.len() > 2 {
        return Err(Error::input(
            place,
            "Fortran-ordered arrays of more than 2 dimensions are not supported",
        ));
    } else {
        data
    };
    Ok(Array { shape, data })
}

/// Reads array `name` from an `.npz` archive, or `None` if the archive has no such array.
pub fn read_npz_array(path: &Path, name: &str) -> Result<Option<Array>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    read_npz_from(
        std::io::BufReader::new(file),
        name,
        &path.display().to_string(),
    )
    .map_err(|e| match e {
        NpzError::Archive(e) => Error::io(path, e),
        NpzError::Other(e) => e,
    })
}

/// Reads array `name` from an `.npz` archive held in memory (`place` names it in errors),
/// or `None` if the archive has no such array: [`read_npz_array`] without the file.
pub fn read_npz_bytes(bytes: &[u8], name: &str, place: &str) -> Result<Option<Array>> {
    read_npz_from(std::io::Cursor::new(bytes), name, place).map_err(|e| match e {
        NpzError::Archive(e) => Error::input(place, format!("not a valid .npz archive: {e}")),
        NpzError::Other(e) => e,
    })
}

/// Why an archive could not be read: the archive itself (an I/O error when it is a file),
/// or one of its arrays.
enum NpzError {
    Archive(std::io::Error),
    Other(Error),
}

fn read_npz_from<R: std::io::Read + std::io::Seek>(
    reader: R,
    name: &str,
    archive_place: &str,
) -> std::result::Result<Option<Array>, NpzError> {
    let mut archive = zip::ZipArchive::new(reader).map_err(|e| NpzError::Archive(e.into()))?;
    let place = format!("{archive_place}: array `{name}`");
    let unreadable = |e: &dyn std::fmt::Display| {
        NpzError::Other(Error::input(&place, format!("cannot be read: {e}")))
    };
    // The member's bytes are read first so that its header can be checked before npyz
    // interprets it (see `check_npy_header`). `numpy.savez` names the member `NAME.npy`.
    let mut member = match archive.by_name(&format!("{name}.npy")) {
        Ok(m) => m,
        Err(zip::result::ZipError::FileNotFound) => return Ok(None),
        Err(e) => return Err(unreadable(&e)),
    };
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut member, &mut bytes).map_err(|e| unreadable(&e))?;
    check_npy_header(&bytes, &place).map_err(NpzError::Other)?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| unreadable(&e))?;
    to_array(npy, &place).map(Some).map_err(NpzError::Other)
}

/// Reads a standalone `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    read_npy_bytes(&bytes, &path.display().to_string())
}

/// Reads a `.npy` file held in memory; `place` names it in errors.
pub fn read_npy_bytes(bytes: &[u8], place: &str) -> Result<Array> {
    check_npy_header(bytes, place)?;
    let npy = npyz::NpyFile::new(bytes)
        .map_err(|e| Error::input(place, format!("not a valid .npy file: {e}")))?;
    to_array(npy, place)
}

/// Refuses a `.npy` header whose shape claims more elements than the bytes after it could
/// hold (at least one byte each), before npyz multiplies the dimensions (which overflows
/// for a shape such as `(2**40, 2**40)`) or anything is allocated for them. A header this
/// cannot find its way through is left to npyz, which refuses it. Also refuses a header
/// with more opening brackets than any numeric or structured array's header needs: npyz's
/// parse of it takes exponential time.
fn check_npy_header(bytes: &[u8], place: &str) -> Result<()> {
    /// Opening brackets a header may hold before npyz is asked to parse it.
    const MAX_HEADER_BRACKETS: usize = 6;
    let Some(rest) = bytes.strip_prefix(b"\x93NUMPY") else {
        return Ok(());
    };
    let (len, start): (usize, usize) = match rest.first() {
        Some(1) if rest.len() >= 4 => (u16::from_le_bytes([rest[2], rest[3]]) as usize, 10),
        Some(2 | 3) if rest.len() >= 6 => (
            u32::from_le_bytes([rest[2], rest[3], rest[4], rest[5]]) as usize,
            12,
        ),
        _ => return Ok(()),
    };
    // A header longer than the file is refused here: npyz would allocate its claimed length
    // (up to 4 GiB for a version 2 or 3 header) before finding the data short.
    let Some(header) = bytes.get(start..start.saturating_add(len)) else {
        return Err(Error::input(
            place,
            format!(
                "not a valid .npy file: its header claims {len} bytes, more than the {} after \
                 the preamble",
                bytes.len().saturating_sub(start)
            ),
        ));
    };
    let header = String::from_utf8_lossy(header);
    // npyz parses the header with a backtracking grammar whose time grows about threefold
    // with every unclosed bracket (fuzzing found 14 bytes of `{` that took minutes). A
    // numeric array's header has two brackets, `{` and the shape's `(`; structured dtypes,
    // which this reader refuses anyway, nest a few more.
    let brackets = header.bytes().filter(|b| b"{[(".contains(b)).count();
    if brackets > MAX_HEADER_BRACKETS {
        return Err(Error::input(
            place,
            format!(
                "not a valid .npy file: its header opens {brackets} brackets (a numeric \
                 array's has 2; at most {MAX_HEADER_BRACKETS} are read)"
            ),
        ));
    }
    let Some(shape) = header
        .split_once("'shape'")
        .and_then(|(_, s)| s.split_once('('))
        .and_then(|(_, s)| s.split_once(')'))
        .map(|(s, _)| s)
    else {
        return Ok(());
    };
    let mut count: u64 = 1;
    for dim in shape.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        let Ok(d) = dim.parse::<u64>() else {
            return Ok(());
        };
        count = count.saturating_mul(d);
    }
    let data_bytes = (bytes.len() - (start + len)) as u64;
    if count > data_bytes {
        return Err(Error::input(
            place,
            format!(
                "not a valid .npy file: its header's shape ({shape}) claims {count} elements, \
                 more than its {data_bytes} bytes of data hold"
            ),
        ));
    }
    Ok(())
}

/// Writes named float64 arrays (shape, row-major data) into a new `.npz` archive at `path`:
/// one deflated `NAME.npy` member per array, as `numpy.savez_compressed` writes them. The
/// members carry zip's fixed 1980-01-01 timestamp, so the same arrays give the same bytes.
pub fn write_npz(path: &Path, arrays: &[(&str, &[usize], &[f64])]) -> Result<()> {
    let io = |e| Error::io(path, e);
    let zip_io = |e: zip::result::ZipError| Error::io(path, e.into());
    let file = std::fs::File::create(path).map_err(io)?;
    let mut zip = zip::ZipWriter::new(std::io::BufWriter::new(file));
    let member = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, shape, data) in arrays {
        let dims: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        zip.start_file(format!("{name}.npy"), member)
            .map_err(zip_io)?;
        let mut w = npyz::WriteOptions::<f64>::new()
            .default_dtype()
            .shape(&dims)
            .writer(&mut zip)
            .begin_nd()
            .map_err(io)?;
        w.extend(data.iter().copied()).map_err(io)?;
        w.finish().map_err(io)?;
    }
    let mut out = zip.finish().map_err(zip_io)?;
    std::io::Write::flush(&mut out).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A version 1 `.npy` of `header` (padded with spaces) and `data`.
    fn npy(header: &str, data: &[u8]) -> Vec<u8> {
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut v = b"\x93NUMPY\x01\x00".to_vec();
        v.extend_from_slice(&(h.len() as u16).to_le_bytes());
        v.extend_from_slice(h.as_bytes());
        v.extend_from_slice(data);
        v
    }

    #[test]
    fn a_plain_header_is_read() {
        let bytes = npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }",
            &[1.5f64.to_le_bytes(), (-2.0f64).to_le_bytes()].concat(),
        );
        let a = read_npy_bytes(&bytes, "a.npy").unwrap();
        assert_eq!(a.data, vec![1.5, -2.0]);
    }

    /// Fuzzing found that npyz's header grammar backtracks exponentially on unclosed
    /// brackets (12 of them took 43 s): such a header is refused before npyz sees it. Seven
    /// extra ones keep the unfixed parse short, so without the check this fails, not hangs.
    #[test]
    fn a_header_of_nested_brackets_is_refused_at_once() {
        let t0 = std::time::Instant::now();
        let header = format!(
            "{{'descr': '<f8', 'fortran_order': False, 'shape': (1,), {}",
            "{".repeat(7)
        );
        let e = read_npy_bytes(&npy(&header, &[0; 8]), "a.npy").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("a.npy") && msg.contains("opens 9 brackets"),
            "{msg}"
        );
        assert!(!msg.contains('\n'));
        assert!(t0.elapsed() < std::time::Duration::from_secs(1));
    }

    /// Archives written by NumPy 2.4 (`tests/data/npz/`): `numpy.savez` (stored members) and
    /// `numpy.savez_compressed` (deflated), `a` C-ordered, `b` Fortran-ordered. The values
    /// are the ones the generating script wrote (`a = arange(6).reshape(2, 3) / 7`).
    #[test]
    fn numpy_archives_stored_and_deflated_are_read() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/npz");
        for file in ["numpy_savez.npz", "numpy_savez_compressed.npz"] {
            let path = dir.join(file);
            let a = read_npz_array(&path, "a").unwrap().expect("a");
            assert_eq!(a.shape, [2, 3], "{file}");
            let want: Vec<f64> = (0..6).map(|k| k as f64 / 7.0).collect();
            assert_eq!(a.data, want, "{file}");
            let b = read_npz_array(&path, "b").unwrap().expect("b");
            assert_eq!(b.shape, [2, 2], "{file}");
            assert_eq!(b.data, [1.5, -2.0, 3.25, 1e-300], "{file}: row-major");
            assert!(read_npz_array(&path, "c").unwrap().is_none(), "{file}");
        }
    }

    /// What `write_npz` writes reads back to the same values, and the same arrays give the
    /// same bytes (no timestamp from the clock in the archive).
    #[test]
    fn written_archives_read_back_and_are_reproducible() {
        let d = tempfile::tempdir().unwrap();
        let data = [0.1, -2.5e-17, 3.0, f64::MAX, 5.0, 6.0];
        let (p1, p2) = (d.path().join("1.npz"), d.path().join("2.npz"));
        for p in [&p1, &p2] {
            write_npz(p, &[("x", &[2, 3], &data), ("y", &[1], &[7.0])]).unwrap();
        }
        assert_eq!(std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
        let x = read_npz_array(&p1, "x").unwrap().unwrap();
        assert_eq!((x.shape, x.data), (vec![2, 3], data.to_vec()));
        let y = read_npz_array(&p1, "y").unwrap().unwrap();
        assert_eq!((y.shape, y.data), (vec![1], vec![7.0]));
    }
}
