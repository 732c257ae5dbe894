//! `rsu inspect FILE...`: decode validation files (PCD, KITTI/nuScenes `.bin`) and print, per file,
//! the format, point count, fields and the xyz bounds (plus the ranges of intensity, ring and time).
//!
//! Points with a non-finite coordinate are dropped and counted; a file whose every point is
//! non-finite is reported as such (an empty cloud, `all_non_finite` in `--json`), not as an
//! ordinary empty file.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rsu_perception::cloud::Cloud;
use rsu_perception::io::CloudFileFormat;
use rsu_perception::io::kitti::read_kitti;
use rsu_perception::io::pcd::{PcdType, read_pcd};
use serde::Serialize;

/// Arguments of `rsu inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// PCD or KITTI `.bin` files (`*.pcd.bin` is read as nuScenes, 5 columns).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// float32 columns per point of `.bin` files, overriding the guess from the name (KITTI 4,
    /// nuScenes 5); at least 3, and one record must fit in the file.
    #[arg(long)]
    pub columns: Option<usize>,
    /// Print one JSON object per file (one per line) instead of text.
    #[arg(long)]
    pub json: bool,
}

/// One declared field of a file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldInfo {
    /// Field name.
    pub name: String,
    /// PCD-style type: `F4`, `U2`, `I1`, ...
    pub datatype: String,
    /// Elements per point.
    pub count: usize,
}

/// Minimum and maximum of one channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Range {
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

/// What `rsu inspect` reports for one file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileReport {
    /// The file as given.
    pub path: PathBuf,
    /// `pcd (ascii)`, `pcd (binary_compressed)`, `kitti bin (4 columns)`, ...
    pub format: String,
    /// Points decoded (kept).
    pub points: usize,
    /// Points the file holds (PCD `POINTS`, `.bin` records), kept or dropped.
    pub points_in_file: usize,
    /// Points dropped because a coordinate was not finite.
    pub dropped_non_finite: usize,
    /// True when the file has points and every one of them is non-finite (the cloud is empty).
    pub all_non_finite: bool,
    /// Fields as the file declares them.
    pub fields: Vec<FieldInfo>,
    /// Per-axis bounds of the decoded points, metres; `None` when empty.
    pub xyz_min_m: Option<[f32; 3]>,
    /// Per-axis upper bounds, metres; `None` when empty.
    pub xyz_max_m: Option<[f32; 3]>,
    /// Intensity range, when the file has intensity.
    pub intensity: Option<Range>,
    /// Ring range, when the file has rings.
    pub ring: Option<Range>,
    /// Time-offset range in nanoseconds, when the file has per-point time.
    pub time_offset_ns: Option<Range>,
}

fn range<T: Copy + Into<f64>>(values: &[T]) -> Option<Range> {
    let mut it = values.iter().map(|v| (*v).into());
    let first = it.next()?;
    Some(it.fold(
        Range {
            min: first,
            max: first,
        },
        |r, v| Range {
            min: r.min.min(v),
            max: r.max.max(v),
        },
    ))
}

fn bounds(cloud: &Cloud) -> (Option<[f32; 3]>, Option<[f32; 3]>) {
    let Some(first) = cloud.xyz.first() else {
        return (None, None);
    };
    let (mut lo, mut hi) = (*first, *first);
    for p in &cloud.xyz {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (Some(lo), Some(hi))
}

/// True when the file starts like a PCD header (for names without a known extension).
fn looks_like_pcd(path: &Path) -> bool {
    let mut head = [0_u8; 64];
    let n = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .unwrap_or(0);
    let text = String::from_utf8_lossy(&head[..n]).to_ascii_uppercase();
    text.starts_with("# .PCD") || text.starts_with("VERSION") || text.starts_with("FIELDS")
}

/// Decodes one file and summarises it.
pub fn inspect_file(path: &Path, columns: Option<usize>) -> anyhow::Result<FileReport> {
    let format = match (CloudFileFormat::from_path(path), columns) {
        (Some(CloudFileFormat::FloatBin { .. }), Some(c)) => {
            CloudFileFormat::FloatBin { columns: c }
        }
        (Some(f), _) => f,
        (None, Some(c)) => CloudFileFormat::FloatBin { columns: c },
        (None, None) if looks_like_pcd(path) => CloudFileFormat::Pcd,
        (None, None) => anyhow::bail!(
            "{}: unknown format (expected .pcd, .bin or .pcd.bin; pass --columns N for raw float32 files)",
            path.display()
        ),
    };
    let (format_name, cloud, in_file, dropped, fields) = match format {
        CloudFileFormat::Pcd => {
            let pcd = read_pcd(path).with_context(|| format!("decoding PCD {}", path.display()))?;
            let fields = pcd
                .header
                .fields
                .iter()
                .map(|f| {
                    let t = match f.kind {
                        PcdType::Float => 'F',
                        PcdType::Signed => 'I',
                        PcdType::Unsigned => 'U',
                    };
                    FieldInfo {
                        name: f.name.clone(),
                        datatype: format!("{t}{}", f.size_bytes),
                        count: f.count,
                    }
                })
                .collect();
            (
                format!("pcd ({})", pcd.header.encoding.as_str()),
                pcd.cloud,
                pcd.header.points,
                pcd.dropped_non_finite,
                fields,
            )
        }
        CloudFileFormat::FloatBin { columns } => {
            let bin = read_kitti(path, columns)
                .with_context(|| format!("decoding float32 .bin {}", path.display()))?;
            let names = ["x", "y", "z", "intensity", "ring"];
            let fields = (0..columns)
                .map(|k| FieldInfo {
                    name: names
                        .get(k)
                        .map_or_else(|| format!("column{k}"), |s| (*s).to_owned()),
                    datatype: "F4".to_owned(),
                    count: 1,
                })
                .collect();
            let kind = if columns == 5 {
                "nuscenes bin"
            } else {
                "kitti bin"
            };
            (
                format!("{kind} ({columns} columns)"),
                bin.cloud,
                bin.records,
                bin.dropped_non_finite,
                fields,
            )
        }
    };
    let (xyz_min_m, xyz_max_m) = bounds(&cloud);
    Ok(FileReport {
        path: path.to_owned(),
        format: format_name,
        points: cloud.len(),
        points_in_file: in_file,
        dropped_non_finite: dropped,
        all_non_finite: in_file > 0 && dropped == in_file,
        fields,
        xyz_min_m,
        xyz_max_m,
        intensity: range(&cloud.intensity),
        ring: range(&cloud.ring),
        time_offset_ns: range(&cloud.time_offset_ns),
    })
}

/// A value as a person reads it: integers whole, fractions at float32 precision (0.99, not 0.99000001).
fn short(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{}", v as i64)
    } else {
        format!("{}", v as f32)
    }
}

/// The report as text lines.
pub fn format_text(r: &FileReport) -> String {
    let mut lines = vec![
        r.path.display().to_string(),
        format!("  format:  {}", r.format),
        format!(
            "  points:  {} of {} ({} non-finite dropped)",
            r.points, r.points_in_file, r.dropped_non_finite
        ),
    ];
    if r.all_non_finite {
        lines.push(format!(
            "  warning: all {} points are non-finite (NaN/inf): the cloud is empty",
            r.points_in_file
        ));
    }
    let fields: Vec<String> = r
        .fields
        .iter()
        .map(|f| match f.count {
            1 => format!("{}:{}", f.name, f.datatype),
            n => format!("{}:{}x{n}", f.name, f.datatype),
        })
        .collect();
    lines.push(format!("  fields:  {}", fields.join(" ")));
    if let (Some(lo), Some(hi)) = (r.xyz_min_m, r.xyz_max_m) {
        lines.push(format!(
            "  bounds:  x [{:.3}, {:.3}] m, y [{:.3}, {:.3}] m, z [{:.3}, {:.3}] m",
            lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
        ));
    }
    for (name, r) in [
        ("intensity", r.intensity),
        ("ring", r.ring),
        ("time ns", r.time_offset_ns),
    ] {
        if let Some(r) = r {
            lines.push(format!("  {name}: [{}, {}]", short(r.min), short(r.max)));
        }
    }
    lines.push(String::new());
    lines.join("\n")
}

/// Runs `rsu inspect`: reports every file, then fails if any could not be decoded.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut failed = 0;
    for path in &args.files {
        match inspect_file(path, args.columns) {
            Ok(report) => {
                if args.json {
                    println!(
                        "{}",
                        serde_json::to_string(&report).context("serialising the report")?
                    );
                } else {
                    print!("{}", format_text(&report));
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("error: {e:#}");
            }
        }
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} files could not be decoded",
            args.files.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh scratch directory under the system temp dir.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rsu_inspect_{name}_{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("mkdir");
        d
    }

    #[test]
    fn reports_pcd_count_fields_and_bounds() {
        let d = scratch("pcd");
        let p = d.join("a.pcd");
        std::fs::write(
            &p,
            "VERSION 0.7\nFIELDS x y z intensity ring\nSIZE 4 4 4 4 1\nTYPE F F F F U\nWIDTH 3\nPOINTS 3\nDATA ascii\n\
             1 -2 3 10 0\n-1 5 0.5 20 7\nnan 0 0 0 0\n",
        )
        .expect("write");
        let r = inspect_file(&p, None).expect("inspect");
        assert_eq!(r.format, "pcd (ascii)");
        assert_eq!((r.points, r.dropped_non_finite), (2, 1));
        assert_eq!(
            r.fields[4],
            FieldInfo {
                name: "ring".into(),
                datatype: "U1".into(),
                count: 1
            }
        );
        assert_eq!(r.xyz_min_m, Some([-1.0, -2.0, 0.5]));
        assert_eq!(r.xyz_max_m, Some([1.0, 5.0, 3.0]));
        assert_eq!(r.ring, Some(Range { min: 0.0, max: 7.0 }));
        assert!(r.time_offset_ns.is_none());
        assert!(format_text(&r).contains("points:  2 of 3 (1 non-finite dropped)"));
        assert!(!r.all_non_finite);
        std::fs::remove_dir_all(d).expect("cleanup");
    }

    #[test]
    fn reports_kitti_bin_and_honours_columns_override() {
        let d = scratch("bin");
        let p = d.join("000.bin");
        let vals: Vec<u8> = [1.0_f32, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.25, 7.0, 8.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&p, &vals).expect("write");
        let r = inspect_file(&p, Some(5)).expect("inspect");
        assert_eq!(r.format, "nuscenes bin (5 columns)");
        assert_eq!(r.points, 2);
        assert_eq!(r.ring, Some(Range { min: 4.0, max: 8.0 }));
        // 40 bytes is not a whole number of 16-byte KITTI records.
        let e = inspect_file(&p, None).expect_err("partial record");
        assert!(format!("{e:#}").contains("not a multiple"), "{e:#}");
        std::fs::remove_dir_all(d).expect("cleanup");
    }

    #[test]
    fn zero_or_huge_columns_are_errors_naming_the_value_not_panics() {
        let d = scratch("columns");
        let p = d.join("000.bin");
        std::fs::write(&p, [0_u8; 32]).expect("write");
        for (columns, says) in [
            (0, "at least 3 columns"),
            (usize::MAX, "overflows"),
            (usize::MAX / 4 + 2, "overflows"),
            (1 << 40, "larger than the 32-byte data"),
        ] {
            let e = inspect_file(&p, Some(columns)).expect_err("must fail");
            let msg = format!("{e:#}");
            assert!(
                msg.contains(says) && msg.contains("000.bin"),
                "{columns}: {msg}"
            );
        }
        std::fs::remove_dir_all(d).expect("cleanup");
    }

    #[test]
    fn all_non_finite_file_is_reported_as_such() {
        let d = scratch("nan");
        let bin = d.join("nan.bin");
        let vals: Vec<u8> = [f32::NAN; 8].iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&bin, &vals).expect("write");
        let pcd = d.join("nan.pcd");
        std::fs::write(
            &pcd,
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3\nDATA ascii\nnan nan nan\nnan 0 0\n1 inf 2\n",
        )
        .expect("write");
        for (p, n) in [(&bin, 2), (&pcd, 3)] {
            let r = inspect_file(p, None).expect("inspect");
            assert_eq!(
                (r.points, r.points_in_file, r.dropped_non_finite),
                (0, n, n)
            );
            assert!(r.all_non_finite);
            assert!(r.xyz_min_m.is_none());
            let text = format_text(&r);
            assert!(
                text.contains(&format!("all {n} points are non-finite")),
                "{text}"
            );
            let json: serde_json::Value = serde_json::to_value(&r).expect("json");
            assert_eq!(json["all_non_finite"], true);
        }
        std::fs::remove_dir_all(d).expect("cleanup");
    }

    #[test]
    fn unknown_extension_is_an_error_naming_the_file() {
        let d = scratch("unknown");
        let p = d.join("notes.txt");
        std::fs::write(&p, "hello").expect("write");
        let e = inspect_file(&p, None).expect_err("unknown");
        assert!(e.to_string().contains("notes.txt"));
        assert!(
            run(Args {
                files: vec![p],
                columns: None,
                json: false
            })
            .is_err()
        );
        std::fs::remove_dir_all(d).expect("cleanup");
    }
}
