//! Point-cloud file I/O: the real PLY clouds under tests/data/clouds, bit-exact round trips
//! through all four writers, hand-written PLY and PCD files exercising what the readers must skip,
//! malformed files whose errors must name the file and the line or byte, and writes that fail.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use aerograsp::formats::cloud::{
    parse_pcd, parse_ply, read_cloud, read_pcd, read_ply, write_cloud, write_pcd, write_pcd_ascii,
    write_ply, write_ply_ascii, CloudFormat,
};
use aerograsp::geometry::PointCloud;
use aerograsp::Error;
use proptest::prelude::*;

/// Counts the bytes each thread has allocated and its peak, so that a test can bound what a
/// reader allocates for a damaged file.
struct CountingAlloc;

thread_local! {
    static LIVE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
    static PEAK: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

// SAFETY: delegates to the system allocator; the counters are plain thread-local cells
// (const-initialised, no destructor), reached with try_with so that teardown cannot fail.
unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        let p = unsafe { std::alloc::System.alloc(layout) };
        if !p.is_null() {
            let _ = LIVE.try_with(|live| {
                let v = live.get() + layout.size();
                live.set(v);
                let _ = PEAK.try_with(|peak| peak.set(peak.get().max(v)));
            });
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(p, layout) };
        let _ = LIVE.try_with(|live| live.set(live.get().saturating_sub(layout.size())));
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// The most bytes this thread held at once while `f` ran, beyond what it held before.
fn peak_allocation<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = LIVE.with(|l| l.get());
    PEAK.with(|p| p.set(before));
    let out = f();
    (out, PEAK.with(|p| p.get()) - before)
}

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/clouds")
        .join(name)
}

/// A fresh, empty directory under the system's temporary directory.
fn scratch_dir() -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "aerograsp-cloud-io-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn bits(cloud: &PointCloud) -> Vec<[u32; 3]> {
    cloud.points.iter().map(|p| p.map(f32::to_bits)).collect()
}

fn f(s: &str) -> f32 {
    s.parse().unwrap()
}

type Writer = fn(&PointCloud, &Path) -> aerograsp::Result<()>;

/// The four writers, each with the file name it writes to.
const WRITERS: [(&str, Writer); 4] = [
    ("binary.ply", write_ply),
    ("ascii.ply", write_ply_ascii),
    ("binary.pcd", write_pcd),
    ("ascii.pcd", write_pcd_ascii),
];

fn assert_round_trips(cloud: &PointCloud, dir: &Path) {
    for (name, writer) in WRITERS {
        let path = dir.join(name);
        writer(cloud, &path).unwrap();
        let back = read_cloud(&path).unwrap();
        assert_eq!(bits(&back), bits(cloud), "{name}");
    }
}

fn names_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

// ---------------------------------------------------------------------------------------------
// Real clouds

#[test]
fn reads_bunny() {
    let cloud = read_cloud(&data("bunny.ply")).unwrap();
    assert_eq!(cloud.len(), 1889);
    assert_eq!(
        cloud.points[0],
        [f("-0.0369122"), f("0.127512"), f("0.00276757")]
    );
    assert_eq!(
        cloud.points[1888],
        [f("-0.0412403"), f("0.152108"), f("-0.00674014")]
    );
}

#[test]
fn reads_parasaurolophus_with_normals_and_faces() {
    let cloud = read_ply(&data("parasaurolophus_6700.ply")).unwrap();
    assert_eq!(cloud.len(), 6700);
    assert_eq!(cloud.points[0], [f("-47.1494"), f("-13.58"), f("-686.019")]);
    assert_eq!(
        cloud.points[6699],
        [f("-49.0609"), f("15.3961"), f("-583.425")]
    );
}

#[test]
fn real_clouds_round_trip_bit_exactly() {
    let dir = scratch_dir();
    for name in ["bunny.ply", "parasaurolophus_6700.ply"] {
        let cloud = read_cloud(&data(name)).unwrap();
        assert_round_trips(&cloud, &dir);
    }
    // Nothing but the four outputs is left behind: no temporary files.
    assert_eq!(
        names_in(&dir),
        ["ascii.pcd", "ascii.ply", "binary.pcd", "binary.ply"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn edge_values_round_trip_bit_exactly() {
    let values = [
        0.0,
        -0.0,
        f32::from_bits(1),
        -f32::from_bits(0x007f_ffff),
        f32::MIN_POSITIVE,
        f32::EPSILON,
        f32::MAX,
        f32::MIN,
        0.1,
        1e-5,
        9.999_999e-6,
        1e7,
        123_456_790.0,
        -3.402_823e38,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ];
    let points = values
        .iter()
        .enumerate()
        .map(|(i, &v)| [v, values[(i + 5) % values.len()], -v])
        .collect();
    let dir = scratch_dir();
    assert_round_trips(&PointCloud::new(points), &dir);
    assert_round_trips(&PointCloud::default(), &dir);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_points_are_kept_by_both_readers_and_dropped_by_retain_finite() {
    let nan = f32::from_bits(0x7fc0_1234);
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0], [nan, 0.0, 0.0], [4.0, 5.0, 6.0]]);
    let dir = scratch_dir();
    let ply = dir.join("n.ply");
    write_ply(&cloud, &ply).unwrap();
    assert_eq!(bits(&read_cloud(&ply).unwrap()), bits(&cloud));
    write_ply_ascii(&cloud, &ply).unwrap();
    let back = read_cloud(&ply).unwrap();
    assert_eq!(back.len(), 3);
    assert!(back.points[1][0].is_nan());
    for writer in [write_pcd, write_pcd_ascii] {
        let pcd = dir.join("n.pcd");
        writer(&cloud, &pcd).unwrap();
        let mut back = read_cloud(&pcd).unwrap();
        assert_eq!(back.len(), 3);
        assert!(back.points[1][0].is_nan());
        assert_eq!(back.retain_finite(), 1);
        assert_eq!(back.points, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn extension_picks_the_format_in_any_case() {
    let dir = scratch_dir();
    let cloud = PointCloud::new(vec![[1.5, -2.25, 3.0]]);
    for name in ["a.PLY", "b.Pcd", "c.ply", "d.pcd"] {
        let path = dir.join(name);
        write_cloud(&cloud, &path).unwrap();
        assert_eq!(read_cloud(&path).unwrap(), cloud);
    }
    assert_eq!(
        CloudFormat::from_path(Path::new("x.PlY")).unwrap(),
        CloudFormat::Ply
    );
    // write_cloud writes binary; the explicit writers are format-exact whatever the extension.
    let head = std::fs::read(dir.join("a.PLY")).unwrap();
    assert!(head.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    let head = std::fs::read(dir.join("b.Pcd")).unwrap();
    assert!(String::from_utf8_lossy(&head).contains("\nDATA binary\n"));
    // An explicit reader ignores the extension.
    let odd = dir.join("cloud.bin");
    write_pcd_ascii(&cloud, &odd).unwrap();
    assert_eq!(read_pcd(&odd).unwrap(), cloud);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn written_headers_are_the_documented_ones() {
    let dir = scratch_dir();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0], [0.5, -0.0, 1e-7]]);
    let pcd = dir.join("h.pcd");
    write_pcd(&cloud, &pcd).unwrap();
    let bytes = std::fs::read(&pcd).unwrap();
    let header = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n\
                  SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n\
                  VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA binary\n";
    assert!(bytes.starts_with(header.as_bytes()));
    assert_eq!(bytes.len(), header.len() + 24);
    write_pcd_ascii(&cloud, &pcd).unwrap();
    let text = std::fs::read_to_string(&pcd).unwrap();
    assert!(text.ends_with("DATA ascii\n1 2 3\n0.5 -0 1e-7\n"), "{text}");
    let ply = dir.join("h.ply");
    write_ply_ascii(&cloud, &ply).unwrap();
    let text = std::fs::read_to_string(&ply).unwrap();
    assert_eq!(
        text,
        "ply\nformat ascii 1.0\ncomment written by aerograsp\nelement vertex 2\n\
         property float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n0.5 -0 1e-7\n"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Hand-written PLY

const EXPECTED: [[f32; 3]; 3] = [[1.0, 2.0, 3.0], [-4.5, 0.25, 6.0], [7.0, -8.0, 9.125]];

const PLY_WITH_FACES: &str =
    "ply\r\nformat ascii 1.0\r\ncomment a comment\r\nobj_info some info\r\n\
                element face 2\r\nproperty list uchar int vertex_indices\r\n\
                element vertex 3\r\nproperty float nx\r\nproperty float z\r\n\
                property uchar red\r\nproperty double y\r\nproperty list ushort float weights\r\n\
                property float x\r\nproperty float confidence\r\n\
                element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\n\
                element empty 5\r\nend_header\r\n\
                3 0 1 2\r\n4 0 1 2 3\r\n\
                0.5 3 255 2 0 1 0.9\r\n\
                \r\n\
                0 6 0 0.25 2 1e3 2.5 -4.5 0.1\r\n\
                0 9.125 7 -8 1 5 7 1\r\n\
                0 1\r\n";

#[test]
fn ply_ascii_skips_faces_before_and_after_vertices_and_other_properties() {
    let cloud = parse_ply(PLY_WITH_FACES.as_bytes(), Path::new("hand.ply")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
}

struct Bin {
    big: bool,
    out: Vec<u8>,
}

impl Bin {
    fn new(header: &str, big: bool) -> Self {
        Bin {
            big,
            out: header.as_bytes().to_vec(),
        }
    }
    fn put(&mut self, le: &[u8], be: &[u8]) -> &mut Self {
        self.out.extend_from_slice(if self.big { be } else { le });
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.out.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.put(&v.to_le_bytes(), &v.to_be_bytes())
    }
    fn i32(&mut self, v: i32) -> &mut Self {
        self.put(&v.to_le_bytes(), &v.to_be_bytes())
    }
    fn i16(&mut self, v: i16) -> &mut Self {
        self.put(&v.to_le_bytes(), &v.to_be_bytes())
    }
    fn f32(&mut self, v: f32) -> &mut Self {
        self.put(&v.to_le_bytes(), &v.to_be_bytes())
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.put(&v.to_le_bytes(), &v.to_be_bytes())
    }
}

fn binary_ply(big: bool) -> Vec<u8> {
    let format = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let header = format!(
        "ply\nformat {format} 1.0\nelement face 2\nproperty list uchar int vertex_indices\n\
         element vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float nx\n\
         element face2 2\nproperty list ushort short idx\nproperty int tag\nend_header\n"
    );
    let mut b = Bin::new(&header, big);
    b.u8(3).i32(0).i32(1).i32(2);
    b.u8(0);
    for p in EXPECTED {
        b.f64(p[0].into())
            .f64(p[1].into())
            .f64(p[2].into())
            .u8(255)
            .u8(10)
            .u8(0)
            .f32(0.5);
    }
    b.u16(2).i16(-1).i16(7).i32(42);
    b.u16(0).i32(-42);
    b.out
}

#[test]
fn ply_binary_both_byte_orders_double_coordinates_colour_and_lists() {
    for big in [false, true] {
        let cloud = parse_ply(&binary_ply(big), Path::new("hand.ply")).unwrap();
        assert_eq!(cloud.points, EXPECTED, "big endian: {big}");
    }
}

#[test]
fn ply_list_inside_the_vertex_element_and_integer_coordinates() {
    let header = "ply\nformat binary_big_endian 1.0\nelement vertex 2\n\
                  property list uchar float extra\nproperty short x\nproperty int y\n\
                  property uchar z\nend_header\n";
    let mut b = Bin::new(header, true);
    b.u8(2).f32(9.0).f32(9.0).i16(-300).i32(70000).u8(200);
    b.u8(0).i16(1).i32(-2).u8(3);
    let cloud = parse_ply(&b.out, Path::new("ints.ply")).unwrap();
    assert_eq!(cloud.points, [[-300.0, 70000.0, 200.0], [1.0, -2.0, 3.0]]);
    let ascii = "ply\nformat ascii 1.0\nelement vertex 2\nproperty char x\nproperty uint y\n\
                 property ushort z\nend_header\n-128 4000000000 65535\n1 2 3\n";
    let cloud = parse_ply(ascii.as_bytes(), Path::new("ints.ply")).unwrap();
    assert_eq!(cloud.points, [[-128.0, 4e9, 65535.0], [1.0, 2.0, 3.0]]);
}

// ---------------------------------------------------------------------------------------------
// Hand-written PCD

#[test]
fn pcd_ascii_with_rgb_and_count_3_fields() {
    let text = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n\
                FIELDS intensity x normal y rgb z\nSIZE 2 4 4 8 4 4\nTYPE U F F F F F\n\
                COUNT 1 1 3 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n\
                DATA ascii\n\
                7 1 0.1 0.2 0.3 2 4.2108e+06 3\n\
                8 -4.5 nan nan nan 0.25 4.2108e+06 6\n\
                \n\
                9 7 1 1 1 -8 0 9.125\n";
    let cloud = parse_pcd(text.as_bytes(), Path::new("rgb.pcd")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
}

#[test]
fn pcd_binary_with_rgb_count_3_and_f8() {
    let header = "VERSION 0.7\nFIELDS x y rgb normal z\nSIZE 4 8 4 4 8\nTYPE F F U F F\n\
                  COUNT 1 1 1 3 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\n\
                  DATA binary\n";
    let mut b = Bin::new(header, false);
    for p in EXPECTED {
        b.f32(p[0]).f64(p[1].into()).i32(0x00ff_8800);
        b.f32(0.0).f32(f32::NAN).f32(1.0).f64(p[2].into());
    }
    let cloud = parse_pcd(&b.out, Path::new("rgb.pcd")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
}

#[test]
fn organised_pcd_keeps_nan_points_for_retain_finite() {
    let header = |data: &str| {
        format!(
            "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n\
             WIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA {data}\n"
        )
    };
    let nan = f32::NAN;
    let grid = [
        [1.0, 2.0, 3.0],
        [nan, nan, nan],
        [-4.5, 0.25, 6.0],
        [nan, 0.0, 0.0],
        [7.0, -8.0, 9.125],
        [0.0, 0.0, nan],
    ];
    let mut b = Bin::new(&header("binary"), false);
    for p in grid {
        b.f32(p[0]).f32(p[1]).f32(p[2]).f32(1.0);
    }
    let mut cloud = parse_pcd(&b.out, Path::new("org.pcd")).unwrap();
    assert_eq!(cloud.len(), 6);
    assert_eq!(cloud.retain_finite(), 3);
    assert_eq!(cloud.points, EXPECTED);
    let mut text = header("ascii");
    for p in grid {
        text += &format!("{} {} {} 1\n", p[0], p[1], p[2]);
    }
    let mut cloud = parse_pcd(text.as_bytes(), Path::new("org.pcd")).unwrap();
    assert_eq!(cloud.retain_finite(), 3);
    assert_eq!(cloud.points, EXPECTED);
}

#[test]
fn pcd_v05_headers() {
    let full = "# .PCD v.5 - Point Cloud Data file format\nVERSION .5\nFIELDS x y z\n\
                SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n\
                1 2 3\n-4.5 0.25 6\n7 -8 9.125\n";
    let cloud = parse_pcd(full.as_bytes(), Path::new("v5.pcd")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
    // The oldest files: COLUMNS, no SIZE/TYPE/COUNT/WIDTH (PCL assumes F 4 1).
    let bare = "VERSION .5\nCOLUMNS x y z\nPOINTS 3\nDATA binary\n";
    let mut b = Bin::new(bare, false);
    for p in EXPECTED {
        b.f32(p[0]).f32(p[1]).f32(p[2]);
    }
    let cloud = parse_pcd(&b.out, Path::new("v5.pcd")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
}

/// A valid LZF stream for `data`: runs of 4 or more equal bytes become back-references, the rest
/// literals.
fn lzf(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut lit: Vec<u8> = Vec::new();
    let flush = |lit: &mut Vec<u8>, out: &mut Vec<u8>| {
        for chunk in lit.chunks(32) {
            out.push(chunk.len() as u8 - 1);
            out.extend_from_slice(chunk);
        }
        lit.clear();
    };
    let mut i = 0;
    while i < data.len() {
        let run = data[i..].iter().take_while(|&&b| b == data[i]).count();
        if run >= 4 {
            // One literal byte, then copy from one byte back.
            lit.push(data[i]);
            flush(&mut lit, &mut out);
            let mut left = run - 1;
            while left >= 3 {
                let len = left.min(264);
                let l = len - 2;
                if l < 7 {
                    out.push((l as u8) << 5);
                } else {
                    out.push(7 << 5);
                    out.push((l - 7) as u8);
                }
                out.push(0); // back = 1
                left -= len;
            }
            lit.extend(std::iter::repeat_n(data[i], left));
            i += run;
        } else {
            lit.push(data[i]);
            i += 1;
        }
    }
    flush(&mut lit, &mut out);
    out
}

fn compressed_pcd(points: &[[f32; 3]], rgb: u32) -> Vec<u8> {
    let n = points.len();
    let header = format!(
        "VERSION 0.7\nFIELDS rgb x y z\nSIZE 4 4 4 4\nTYPE U F F F\nCOUNT 1 1 1 1\n\
         WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary_compressed\n"
    );
    let mut raw = Vec::new();
    for _ in 0..n {
        raw.extend_from_slice(&rgb.to_le_bytes());
    }
    for axis in 0..3 {
        for p in points {
            raw.extend_from_slice(&p[axis].to_le_bytes());
        }
    }
    let packed = lzf(&raw);
    let mut out = header.into_bytes();
    out.extend_from_slice(&(packed.len() as u32).to_le_bytes());
    out.extend_from_slice(&(raw.len() as u32).to_le_bytes());
    out.extend_from_slice(&packed);
    out
}

#[test]
fn pcd_binary_compressed() {
    let cloud = parse_pcd(&compressed_pcd(&EXPECTED, 0), Path::new("c.pcd")).unwrap();
    assert_eq!(cloud.points, EXPECTED);
    // Long runs: extended back-references, overlapping copies.
    let mut points = vec![[0.0f32; 3]; 300];
    points[17] = [1.0, f32::NAN, 2.0];
    points[299] = [3.0, 4.0, 5.0];
    let mut cloud = parse_pcd(&compressed_pcd(&points, 0xffff_ffff), Path::new("c.pcd")).unwrap();
    assert_eq!(cloud.len(), 300);
    assert_eq!(cloud.retain_finite(), 1);
    assert_eq!(cloud.len(), 299);
    assert_eq!(cloud.points[298], [3.0, 4.0, 5.0]);
}

/// `DATA binary_compressed` as PCL 1.13 writes it: `bunny24_pcl_compressed.pcd`, made by
/// `tests/data/clouds/make_pcl_compressed.sh` with `pcl_convert_pcd_ascii_binary in out 2` from
/// the first 24 bunny points as a 6x4 organised cloud with points 5 and 11 set to NaN and a
/// constant `rgb`: LZF with back-references, the file zero-padded to 4096 bytes as PCL does.
#[test]
fn pcd_binary_compressed_written_by_pcl() {
    let mut cloud = read_cloud(&data("bunny24_pcl_compressed.pcd")).unwrap();
    assert_eq!(cloud.len(), 24);
    assert_eq!(cloud.retain_finite(), 2);
    let bytes = std::fs::read(data("bunny24_pcl_compressed.pcd")).unwrap();
    assert_eq!(bytes.len(), 4096);
    let bunny = read_cloud(&data("bunny.ply")).unwrap();
    let expected: Vec<[f32; 3]> = (0..24)
        .filter(|&i| i != 5 && i != 11)
        .map(|i| bunny.points[i])
        .collect();
    assert_eq!(bits(&cloud), bits(&PointCloud::new(expected)));
}

// ---------------------------------------------------------------------------------------------
// Malformed files

const PLY_HEAD: &str = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\n\
                        property float y\nproperty float z\nend_header\n";
const PCD_HEAD: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
                        WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n";

fn binary_ply_head(n: &str) -> String {
    format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\n\
         property float y\nproperty float z\nend_header\n"
    )
}

fn cat(a: &str, b: &[u8]) -> Vec<u8> {
    let mut v = a.as_bytes().to_vec();
    v.extend_from_slice(b);
    v
}

#[test]
fn malformed_files_name_the_file_and_the_place() {
    let ply_bin_len = binary_ply_head("2").len();
    let pcd_bin_len = PCD_HEAD.len() + "DATA binary\n".len();
    let big = binary_ply_head("18446744073709551615");
    let huge_pcd = "FIELDS x y z\nPOINTS 9223372036854775807\nDATA binary\n";
    let faces = |count: &str| {
        format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n\
             property float y\nproperty float z\nelement face 1\n\
             property list {count} int vertex_indices\nend_header\n"
        )
    };
    let cases: Vec<(&str, Vec<u8>, String, &str)> = vec![
        ("empty.ply", vec![], "line 1".into(), "not a PLY file"),
        ("empty.pcd", vec![], "line 1".into(), "no DATA line"),
        (
            "magic.ply",
            b"plyx\nformat ascii 1.0\n".to_vec(),
            "line 1".into(),
            "first line must be \"ply\"",
        ),
        (
            "format.ply",
            b"ply\nformat ebcdic 1.0\nend_header\n".to_vec(),
            "line 2".into(),
            "unknown format \"ebcdic\"",
        ),
        (
            "nox.ply",
            b"ply\nformat ascii 1.0\ncomment c\nelement vertex 1\nproperty float y\n\
              property float z\nend_header\n1 2\n"
                .to_vec(),
            "line 4".into(),
            "no property x",
        ),
        (
            "type.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float33 x\nend_header\n".to_vec(),
            "line 4".into(),
            "unknown property type \"float33\"",
        ),
        (
            "count.ply",
            b"ply\nformat ascii 1.0\nelement vertex -5\n".to_vec(),
            "line 3".into(),
            "bad element count \"-5\"",
        ),
        (
            "noend.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n".to_vec(),
            "line 4".into(),
            "no end_header",
        ),
        (
            "nonum.ply",
            cat(PLY_HEAD, b"1 2 3\n4 abc 6\n"),
            "line 9".into(),
            "bad number \"abc\"",
        ),
        (
            "short.ply",
            cat(PLY_HEAD, b"1 2 3\n"),
            "line 8".into(),
            "file ends after 1 of 2 vertex elements",
        ),
        (
            "more.ply",
            cat(PLY_HEAD, b"1 2 3\n4 5 6\n\n7 8 9\n"),
            "line 11".into(),
            "data after the 2 vertex elements that the header declares (is a count too low?)",
        ),
        (
            "more_bin.ply",
            cat(&binary_ply_head("2"), &[0; 36]),
            format!("byte {}", ply_bin_len + 24),
            "12 bytes after the 2 vertex elements that the header declares",
        ),
        (
            "more.pcd",
            cat(PCD_HEAD, b"DATA ascii\n1 2 3\n4 5 6\n7 8 9\n"),
            "line 13".into(),
            "data after the 2 points that the header declares (is a count too low?)",
        ),
        (
            "more_bin.pcd",
            cat(&format!("{PCD_HEAD}DATA binary\n"), &[0; 25]),
            format!("byte {}", pcd_bin_len + 24),
            "1 bytes after the 2 points that the header declares",
        ),
        (
            "fewvalues.ply",
            cat(PLY_HEAD, b"1 2 3\n4 5\n"),
            "line 9".into(),
            "line ends before property z",
        ),
        (
            "extra.ply",
            cat(PLY_HEAD, b"1 2 3 4\n4 5 6\n"),
            "line 8".into(),
            "unexpected value \"4\"",
        ),
        (
            "trunc.ply",
            cat(&binary_ply_head("2"), &[0; 20]),
            format!("byte {ply_bin_len}"),
            "needs 24 bytes (2 × 12), the file has 20 left",
        ),
        (
            "huge.ply",
            cat(&big, &[0; 12]),
            format!("byte {}", big.len()),
            "needs 221360928884514619380 bytes",
        ),
        (
            "hugeascii.ply",
            b"ply\nformat ascii 1.0\nelement vertex 18446744073709551615\nproperty float x\n\
              property float y\nproperty float z\nend_header\n1 2 3\n"
                .to_vec(),
            "line 8".into(),
            "file ends after 1 of 18446744073709551615 vertex elements",
        ),
        (
            "list.ply",
            cat(&faces("uchar"), &[255, 1, 0, 0, 0]),
            format!("byte {}", faces("uchar").len() + 1),
            "face 0 of 1, property vertex_indices needs 1020 bytes, the file has 4 left",
        ),
        (
            "negative.ply",
            cat(&faces("char"), &[0xff]),
            format!("byte {}", faces("char").len()),
            "negative list count -1",
        ),
        (
            "listx.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\n\
              property float y\nproperty float z\nend_header\n"
                .to_vec(),
            "line 3".into(),
            "property x of element vertex is a list",
        ),
        (
            "novertex.ply",
            b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int v\nend_header\n"
                .to_vec(),
            "line 5".into(),
            "no vertex element",
        ),
        (
            "binary.ply",
            b"ply\nformat ascii 1.0\n\xff\xfe\x00\x01".to_vec(),
            "line 3".into(),
            "not text",
        ),
        (
            "size.pcd",
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n".to_vec(),
            "line 3".into(),
            "SIZE has 2 values but FIELDS names 3 fields",
        ),
        (
            "nox.pcd",
            b"# comment\nVERSION 0.7\nFIELDS a y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
              POINTS 0\nDATA ascii\n"
                .to_vec(),
            "line 3".into(),
            "no field x",
        ),
        (
            "type.pcd",
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F Q F\n".to_vec(),
            "line 4".into(),
            "unknown TYPE \"Q\"",
        ),
        (
            "f2.pcd",
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 2 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n".to_vec(),
            "line 4".into(),
            "field y: TYPE F with SIZE 2 is not supported",
        ),
        (
            "countx.pcd",
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 2 1 1\nPOINTS 0\n\
              DATA ascii\n"
                .to_vec(),
            "line 5".into(),
            "field x has COUNT 2, expected 1",
        ),
        (
            "points.pcd",
            cat(PCD_HEAD, b"DATA ascii\n").replace_str("POINTS 2", "POINTS 3"),
            "line 9".into(),
            "POINTS 3 is not WIDTH 2 × HEIGHT 1",
        ),
        (
            "nonum.pcd",
            cat(PCD_HEAD, b"DATA ascii\n1 2 3\n4 5 abc\n"),
            "line 12".into(),
            "point 1: bad number \"abc\" for z",
        ),
        (
            "values.pcd",
            cat(PCD_HEAD, b"DATA ascii\n1 2 3 4\n"),
            "line 11".into(),
            "point 0 has 4 values, the fields need 3",
        ),
        (
            "short.pcd",
            cat(PCD_HEAD, b"DATA ascii\n1 2 3\n"),
            "line 11".into(),
            "file ends after 1 of 2 points",
        ),
        (
            "trunc.pcd",
            cat(PCD_HEAD, b"DATA binary\n\0\0\0\0\0\0\0\0\0\0\0\0\0"),
            format!("byte {pcd_bin_len}"),
            "expected 24 bytes (2 points × 12 bytes), found 13",
        ),
        (
            "huge.pcd",
            cat(huge_pcd, b"\0\0\0\0"),
            format!("byte {}", huge_pcd.len()),
            "expected 110680464442257309684 bytes",
        ),
        (
            "data.pcd",
            cat(PCD_HEAD, b"DATA gzip\n"),
            "line 10".into(),
            "unknown DATA \"gzip\"",
        ),
        (
            "key.pcd",
            b"VERSION 0.7\nFIELD x y z\n".to_vec(),
            "line 2".into(),
            "unknown header keyword \"FIELD\"",
        ),
        (
            "viewpoint.pcd",
            b"VERSION 0.7\nVIEWPOINT 0 0 0 1 0 0\n".to_vec(),
            "line 2".into(),
            "VIEWPOINT needs 7 values, found 6",
        ),
        (
            "width.pcd",
            b"VERSION 0.7\nWIDTH abc\n".to_vec(),
            "line 2".into(),
            "bad WIDTH \"abc\"",
        ),
        (
            "compressed.pcd",
            cat(
                PCD_HEAD,
                b"DATA binary_compressed\n\x10\0\0\0\x18\0\0\0\x01",
            ),
            format!("byte {}", PCD_HEAD.len() + 23 + 8),
            "expected 16 compressed bytes, found 1",
        ),
        (
            "backref.pcd",
            cat(
                PCD_HEAD,
                b"DATA binary_compressed\n\x03\0\0\0\x18\0\0\0\x00\x00\xe0",
            ),
            format!("byte {}", PCD_HEAD.len() + 23 + 8 + 2),
            "back-reference passes the end",
        ),
        (
            "backref2.pcd",
            cat(
                PCD_HEAD,
                b"DATA binary_compressed\n\x02\0\0\0\x18\0\0\0\x20\x00",
            ),
            format!("byte {}", PCD_HEAD.len() + 23 + 8),
            "back-reference 1 bytes before the start",
        ),
        (
            "usize.pcd",
            cat(PCD_HEAD, b"DATA binary_compressed\n\x00\0\0\0\x17\0\0\0"),
            format!("byte {}", PCD_HEAD.len() + 23 + 4),
            "uncompressed size 23 is not 2 points × 12 bytes = 24",
        ),
        (
            "cloud.xyz",
            b"1 2 3\n".to_vec(),
            "extension".into(),
            "unsupported point-cloud extension \".xyz\"",
        ),
    ];
    let dir = scratch_dir();
    for (name, bytes, location, fragment) in &cases {
        let path = write_file(&dir, name, bytes);
        let err = read_cloud(&path).expect_err(name);
        assert!(matches!(err, Error::Cloud { .. }), "{name}: {err:?}");
        let shown = err.to_string();
        let want = format!("{}: {location}: ", path.display());
        assert!(shown.starts_with(&want), "{name}: {shown:?} lacks {want:?}");
        assert!(
            shown.contains(fragment),
            "{name}: {shown:?} lacks {fragment:?}"
        );
    }
    // A file that does not exist is an I/O error naming it.
    let missing = dir.join("missing.ply");
    let shown = read_cloud(&missing).unwrap_err().to_string();
    assert!(shown.starts_with(&missing.display().to_string()), "{shown}");
    let _ = std::fs::remove_dir_all(&dir);
}

trait ReplaceStr {
    fn replace_str(self, from: &str, to: &str) -> Vec<u8>;
}

impl ReplaceStr for Vec<u8> {
    fn replace_str(self, from: &str, to: &str) -> Vec<u8> {
        String::from_utf8(self)
            .unwrap()
            .replace(from, to)
            .into_bytes()
    }
}

// ---------------------------------------------------------------------------------------------
// Failed writes

#[test]
fn write_into_a_missing_directory_fails_and_creates_nothing() {
    let dir = scratch_dir();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0]]);
    for (name, writer) in WRITERS {
        let path = dir.join("no/such/dir").join(name);
        let shown = writer(&cloud, &path).unwrap_err().to_string();
        assert!(shown.starts_with(&path.display().to_string()), "{shown}");
    }
    assert!(names_in(&dir).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn failed_write_keeps_the_existing_target_and_leaves_no_temporary() {
    let dir = scratch_dir();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0]]);
    // The target is a non-empty directory: the final rename fails after the data was written.
    let target = dir.join("taken.ply");
    std::fs::create_dir(&target).unwrap();
    let inside = write_file(&target, "keep.txt", b"precious");
    for (_, writer) in WRITERS {
        assert!(writer(&cloud, &target).is_err());
    }
    assert_eq!(std::fs::read(&inside).unwrap(), b"precious");
    assert_eq!(names_in(&dir), ["taken.ply"]);
    // An unsupported extension is refused before anything is written.
    let txt = write_file(&dir, "cloud.txt", b"precious");
    assert!(write_cloud(&cloud, &txt).is_err());
    assert_eq!(std::fs::read(&txt).unwrap(), b"precious");
    // A successful write replaces a longer file completely.
    let ply = write_file(&dir, "old.ply", &[b'x'; 4096]);
    write_ply_ascii(&cloud, &ply).unwrap();
    assert_eq!(read_cloud(&ply).unwrap(), cloud);
    assert_eq!(names_in(&dir), ["cloud.txt", "old.ply", "taken.ply"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A write whose final rename fails (the target is a non-empty directory: this holds for root
/// too, which ignores permissions) reports the file, leaves the target as it was and leaves no
/// temporary file behind.
#[test]
fn a_failed_rename_keeps_the_target_and_leaves_no_temporary() {
    let dir = scratch_dir();
    let target = dir.join("taken.ply");
    std::fs::create_dir(&target).unwrap();
    std::fs::write(target.join("inside"), b"precious").unwrap();
    let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0]]);
    for (_, writer) in WRITERS {
        let err = writer(&cloud, &target).unwrap_err();
        assert!(err.to_string().contains("taken.ply"), "{err}");
        assert_eq!(std::fs::read(target.join("inside")).unwrap(), b"precious");
        assert_eq!(names_in(&dir), ["taken.ply"]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(unix)]
#[test]
fn write_into_a_read_only_directory_keeps_the_existing_file() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch_dir();
    let target = write_file(&dir, "old.pcd", b"precious");
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o555)).unwrap();
    // Root ignores directory permissions: then `a_failed_rename_keeps_the_target_and_leaves_no_
    // temporary` covers the same guarantee.
    let probe = dir.join("probe");
    let enforced = std::fs::write(&probe, b"").is_err();
    let _ = std::fs::remove_file(&probe);
    if enforced {
        let cloud = PointCloud::new(vec![[1.0, 2.0, 3.0]]);
        for (_, writer) in WRITERS {
            let err = writer(&cloud, &target).unwrap_err();
            assert!(err.to_string().contains("old.pcd"), "{err}");
        }
        assert_eq!(std::fs::read(&target).unwrap(), b"precious");
        assert_eq!(names_in(&dir), ["old.pcd"]);
    }
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Properties

fn any_non_nan() -> impl Strategy<Value = f32> {
    prop_oneof![
        any::<u32>().prop_map(f32::from_bits),
        -1000.0f32..1000.0,
        Just(0.0f32),
        Just(-0.0f32),
    ]
    .prop_filter("NaN", |v| !v.is_nan())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_clouds_round_trip_through_every_writer(
        points in proptest::collection::vec([any_non_nan(), any_non_nan(), any_non_nan()], 0..40),
    ) {
        let dir = scratch_dir();
        let cloud = PointCloud::new(points);
        for (name, writer) in WRITERS {
            let path = dir.join(name);
            writer(&cloud, &path).unwrap();
            let back = read_cloud(&path).unwrap();
            prop_assert_eq!(bits(&back), bits(&cloud), "{}", name);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    /// Truncated files and flipped bytes (counts, types, list lengths, LZF control bytes) give
    /// errors or clouds, never panics or huge allocations: a reader never holds more than
    /// 64 bytes per input byte plus 64 KiB, whatever counts the damaged header declares.
    #[test]
    fn damaged_files_never_panic(
        which in 0usize..7, cut in any::<prop::sample::Index>(),
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..4),
        declared in prop_oneof![Just(None), any::<u32>().prop_map(|n| Some(u64::from(n))), Just(Some(u64::MAX))],
    ) {
        // Some files declare a count far beyond their size (the header's 2 or 3 replaced).
        let claim = |text: String| match declared {
            Some(n) => text
                .replace("element vertex 2", &format!("element vertex {n}"))
                .replace("element vertex 3", &format!("element vertex {n}"))
                .replace("WIDTH 2", &format!("WIDTH {n}"))
                .replace("POINTS 2", &format!("POINTS {n}"))
                .replace("WIDTH 7", &format!("WIDTH {n}"))
                .replace("POINTS 7", &format!("POINTS {n}")),
            None => text,
        };
        let with_claim = |b: Vec<u8>| {
            // Only the header is text; the binary body stays as it is.
            let split = b.windows(5).position(|w| w == b"DATA " || w == b"end_h").unwrap_or(0);
            let end = b[split..].iter().position(|&c| c == b'\n').map_or(b.len(), |i| split + i + 1);
            let mut out = claim(String::from_utf8_lossy(&b[..end]).into_owned()).into_bytes();
            out.extend_from_slice(&b[end..]);
            out
        };
        let mut bytes = with_claim(match which {
            0 => binary_ply(false),
            1 => binary_ply(true),
            2 => cat(PLY_HEAD, b"1 2 3\n4 5 6\n"),
            3 => compressed_pcd(&EXPECTED, 7),
            4 => cat(PCD_HEAD, b"DATA ascii\n1 2 3\n4 5 6\n"),
            5 => cat(PCD_HEAD, &[b"DATA binary\n".as_slice(), &[0x41; 24]].concat()),
            _ => PLY_WITH_FACES.as_bytes().to_vec(),
        });
        for (at, v) in flips {
            let i = at.index(bytes.len());
            bytes[i] = v;
        }
        bytes.truncate(cut.index(bytes.len() + 1));
        let path = Path::new("damaged");
        let (_, peak) = peak_allocation(|| {
            if matches!(which, 0..=2 | 6) { parse_ply(&bytes, path) } else { parse_pcd(&bytes, path) }
        });
        prop_assert!(peak <= 64 * bytes.len() + (64 << 10), "{} bytes in, {peak} allocated", bytes.len());
    }
}

#[test]
fn a_final_newline_after_the_declared_data_is_not_more_data() {
    let ply = cat(&binary_ply_head("2"), &[0; 24]);
    for tail in [&b""[..], b"\n", b"\r\n \t\n"] {
        let mut bytes = ply.clone();
        bytes.extend_from_slice(tail);
        let cloud = parse_ply(&bytes, Path::new("t.ply")).unwrap();
        assert_eq!(cloud.points, vec![[0.0; 3]; 2]);
        let mut pcd = cat(&format!("{PCD_HEAD}DATA binary\n"), &[0; 24]);
        pcd.extend_from_slice(tail);
        assert_eq!(parse_pcd(&pcd, Path::new("t.pcd")).unwrap().len(), 2);
    }
    // One byte that is not white space is refused.
    let mut bytes = ply.clone();
    bytes.extend_from_slice(b"\nx");
    assert!(parse_ply(&bytes, Path::new("t.ply")).is_err());
}
