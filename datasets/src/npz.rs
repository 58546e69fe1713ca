//! NumPy `.npz` files: a ZIP archive (stored, no compression) of `.npy` arrays, written
//! without a zip dependency. Readers: `numpy.load`.

/// One array of an npz file.
pub enum Array {
    /// float64 with a shape.
    F64(Vec<usize>, Vec<f64>),
    /// int64 with a shape.
    I64(Vec<usize>, Vec<i64>),
    /// Unicode strings (NumPy `<U`), one dimension.
    Str(Vec<String>),
}

fn npy(a: &Array) -> Vec<u8> {
    let shape_text = |s: &[usize]| match s {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            s.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let (descr, shape, body): (String, String, Vec<u8>) = match a {
        Array::F64(s, v) => (
            "<f8".into(),
            shape_text(s),
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ),
        Array::I64(s, v) => (
            "<i8".into(),
            shape_text(s),
            v.iter().flat_map(|x| x.to_le_bytes()).collect(),
        ),
        Array::Str(v) => {
            let width = v
                .iter()
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
                .max(1);
            let mut body = Vec::with_capacity(v.len() * width * 4);
            for s in v {
                let mut n = 0;
                for c in s.chars() {
                    body.extend((c as u32).to_le_bytes());
                    n += 1;
                }
                body.extend(std::iter::repeat_n(0u8, (width - n) * 4));
            }
            (format!("<U{width}"), shape_text(&[v.len()]), body)
        }
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + header length (2) + header, padded to 64 bytes with a newline.
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + body.len());
    out.extend(b"\x93NUMPY\x01\x00");
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(body);
    out
}

/// The CRC-32 of ZIP and PNG (polynomial 0xEDB88320).
pub fn crc32(data: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, t) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *t = c;
    }
    let mut c = !0u32;
    for &b in data {
        c = table[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// The bytes of an npz archive holding `arrays` under their names (`name.npy` members).
/// ZIP64 is not written: each member and the archive must stay under 4 GiB.
pub fn archive(arrays: &[(&str, Array)]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, a) in arrays {
        let data = npy(a);
        let fname = format!("{name}.npy");
        let (size, offset) = (
            u32::try_from(data.len()).map_err(|_| format!("{name}: over 4 GiB"))?,
            u32::try_from(out.len()).map_err(|_| "the archive is over 4 GiB".to_string())?,
        );
        let crc = crc32(&data);
        let common = |v: &mut Vec<u8>| {
            v.extend(20u16.to_le_bytes()); // version needed
            v.extend(0u16.to_le_bytes()); // flags
            v.extend(0u16.to_le_bytes()); // stored
            v.extend(0u16.to_le_bytes()); // time
            v.extend(0x21u16.to_le_bytes()); // date 1980-01-01
            v.extend(crc.to_le_bytes());
            v.extend(size.to_le_bytes());
            v.extend(size.to_le_bytes());
            v.extend((fname.len() as u16).to_le_bytes());
            v.extend(0u16.to_le_bytes()); // extra
        };
        out.extend(0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend(fname.as_bytes());
        out.extend(&data);
        central.extend(0x0201_4b50u32.to_le_bytes());
        central.extend(20u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend(0u16.to_le_bytes()); // comment
        central.extend(0u16.to_le_bytes()); // disk
        central.extend(0u16.to_le_bytes()); // internal attributes
        central.extend(0u32.to_le_bytes()); // external attributes
        central.extend(offset.to_le_bytes());
        central.extend(fname.as_bytes());
    }
    let cd_offset =
        u32::try_from(out.len()).map_err(|_| "the archive is over 4 GiB".to_string())?;
    let cd_size = central.len() as u32;
    out.extend(central);
    out.extend(0x0605_4b50u32.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out.extend((arrays.len() as u16).to_le_bytes());
    out.extend((arrays.len() as u16).to_le_bytes());
    out.extend(cd_size.to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_is_the_zip_checksum() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn an_npy_header_is_64_byte_aligned_and_holds_the_shape() {
        let b = npy(&Array::F64(vec![2, 3], vec![0.0; 6]));
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(h.contains("'shape': (2, 3)") && h.contains("'<f8'"), "{h}");
        assert_eq!(b.len(), 10 + hl + 48);
        let s = npy(&Array::Str(vec!["ab".into(), "xyz".into()]));
        let hl = u16::from_le_bytes([s[8], s[9]]) as usize;
        assert!(
            std::str::from_utf8(&s[10..10 + hl])
                .unwrap()
                .contains("'<U3'")
        );
        assert_eq!(s.len(), 10 + hl + 2 * 3 * 4);
    }
}
