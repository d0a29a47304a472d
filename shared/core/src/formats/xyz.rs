//! `.xyz` text point sets: one point per line, `x y z` separated by spaces, tabs, commas or
//! semicolons; further columns are ignored; empty lines and `#` / `//` comments are skipped.

use super::asset::{FormatError, PointAsset};
use glam::Vec3;

/// Parses an `.xyz` point set.
///
/// # Errors
/// [`FormatError::Xyz`] with the line number for a line with fewer than 3 numbers;
/// [`FormatError::NoGeometry`] for a file without points.
pub fn parse_xyz(bytes: &[u8]) -> Result<PointAsset, FormatError> {
    let text = String::from_utf8_lossy(bytes);
    let mut positions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let mut p = [0.0f32; 3];
        let mut tokens = line.split(|c: char| c.is_whitespace() || c == ',' || c == ';').filter(|s| !s.is_empty());
        for (k, slot) in p.iter_mut().enumerate() {
            let tok = tokens
                .next()
                .ok_or_else(|| FormatError::Xyz { line: i + 1, message: format!("expected 3 numbers, found {k}") })?;
            *slot = match tok.parse::<f32>() {
                Ok(v) if v.is_finite() => v,
                _ => return Err(FormatError::Xyz { line: i + 1, message: format!("bad number {tok:?}") }),
            };
        }
        positions.push(Vec3::from(p));
    }
    if positions.is_empty() {
        return Err(FormatError::NoGeometry("XYZ"));
    }
    Ok(PointAsset { positions, ..Default::default() })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn parses_columns_and_reports_lines() {
        let p = parse_xyz(b"# header\n1 2 3 0.5 0.5\n\n4,5,6\n").unwrap();
        assert_eq!(p.positions, vec![Vec3::new(1.0, 2.0, 3.0), Vec3::new(4.0, 5.0, 6.0)]);
        assert!(matches!(parse_xyz(b"1 2 3\n1 2\n"), Err(FormatError::Xyz { line: 2, .. })));
        assert!(matches!(parse_xyz(b"1 2 nan\n"), Err(FormatError::Xyz { line: 1, .. })));
        assert!(matches!(parse_xyz(b"\n"), Err(FormatError::NoGeometry(_))));
    }
}
