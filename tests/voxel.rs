//! Voxelisation against PCL's `VoxelGrid` (oracle outputs made with Debian's pcl-tools, see
//! tests/data/clouds/README.md): equal voxel counts, the same voxels, and centroids within
//! leaf / 2000. Our coordinates are quantised to leaf / 1024 and corrected by half a quantum, so a
//! centroid is off by at most leaf / 2048 plus the f32 rounding of the inputs and of PCL's own
//! float32 sums.

mod common;

use aerograsp::fallback::voxelize::voxelize;

fn oracle(rel: &str) -> (usize, Vec<[f64; 3]>) {
    let text = std::fs::read_to_string(common::data(rel)).unwrap();
    let mut count = 0;
    let mut pts = Vec::new();
    for l in text.lines() {
        if let Some(c) = l.strip_prefix("# count:") {
            count = c.trim().parse().unwrap();
        } else if !l.starts_with('#') && !l.trim().is_empty() {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            pts.push([v[0], v[1], v[2]]);
        }
    }
    (count, pts)
}

#[test]
fn voxel_grid_matches_pcl() {
    for (cloud, leaves) in [
        ("bunny", ["0.005", "0.01", "0.02"]),
        ("parasaurolophus", ["5", "10", "20"]),
    ] {
        let file = if cloud == "bunny" {
            "clouds/bunny.ply".to_string()
        } else {
            "clouds/parasaurolophus_6700.ply".to_string()
        };
        let pts = common::ply_xyz(&file);
        for leaf_s in leaves {
            let leaf: f64 = leaf_s.parse().unwrap();
            let (count, pcl) = oracle(&format!("clouds/voxel_{cloud}_leaf{leaf_s}.txt"));
            assert_eq!(count, pcl.len());
            let ours = voxelize(&pts, leaf).unwrap();
            let diff = ours.len().abs_diff(count) as f64 / count as f64;
            // Centroids, matched through the voxel that contains them.
            let mut matched = 0;
            let mut worst = 0f64;
            for c in &pcl {
                let key = c.map(|v| (v / leaf).floor() as i32);
                if let Ok(i) = ours.binary_search_by(|v| v.key.cmp(&key)) {
                    matched += 1;
                    for (o, p) in ours[i].centroid.iter().zip(c) {
                        worst = worst.max((o - p).abs());
                    }
                }
            }
            println!("{cloud} leaf {leaf}: PCL {count} ours {} ({:.3} %), matched {matched}, worst centroid error {:.2e} (leaf/{:.0})", ours.len(), 100.0 * diff, worst, leaf / worst);
            assert_eq!(ours.len(), count, "{cloud} {leaf}");
            assert_eq!(
                matched, count,
                "{cloud} {leaf}: every PCL voxel is one of ours"
            );
            assert!(worst <= leaf / 2000.0, "{cloud} {leaf}: {worst}");
        }
    }
}
