//! A small dataset export: counts, split by corridor, labels that match the geometry.

use sim::dataset::{DatasetConfig, ImageFormat, export, test_corridors};
use sim::{Camera, Pose};

fn small() -> DatasetConfig {
    DatasetConfig {
        corridors: 8,
        test_corridors: 3,
        translation_train: 100,
        translation_test: 40,
        rotation_train: 50,
        rotation_test: 20,
        format: ImageFormat::Png,
        ..DatasetConfig::default()
    }
}

#[test]
fn export_writes_labelled_images_split_by_corridor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("set");
    let config = small();
    let summary = export(&config, &out, &|_| {}).unwrap();
    assert_eq!(summary.images(), 210);
    assert!(!dir.path().join("set.part").exists());
    let test = test_corridors(&config);
    assert_eq!(test.len(), 3);
    assert!(out.join("README.md").exists());
    let camera = Camera::default();
    for (subset, split, expected) in [
        ("translation", "train", 100),
        ("translation", "test", 40),
        ("rotation", "train", 50),
        ("rotation", "test", 20),
    ] {
        let csv = std::fs::read_to_string(out.join(subset).join(split).join("labels.csv")).unwrap();
        let rows: Vec<Vec<&str>> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        assert_eq!(rows.len(), expected, "{subset}/{split}");
        let mut kinds = std::collections::BTreeSet::new();
        for row in &rows {
            let corridor: u32 = row[1].parse().unwrap();
            assert_eq!(test.contains(&corridor), split == "test", "{row:?}");
            let pose = Pose {
                x_m: row[3].parse().unwrap(),
                y_m: row[4].parse().unwrap(),
                yaw_rad: row[5].parse().unwrap(),
            };
            let labels = camera.labels(&pose).unwrap();
            let angle: f64 = row[6].parse().unwrap();
            let distance: f64 = row[8].parse().unwrap();
            assert!((angle - labels.angle_rad).abs() < 1e-5);
            assert!((distance - labels.distance).abs() < 1e-5);
            if subset == "rotation" {
                assert_eq!(pose.y_m, 0.0, "rotation poses are on the CBL");
            }
            let image =
                image::open(out.join(subset).join(split).join("images").join(row[0])).unwrap();
            assert_eq!((image.width(), image.height()), (320, 180));
            kinds.insert(row[9].to_string());
        }
        let fixed = if subset == "translation" { 9 } else { 3 };
        assert_eq!(kinds.len(), fixed + 1, "{subset}/{split}: {kinds:?}");
    }
}

#[test]
fn export_is_deterministic_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let config = DatasetConfig {
        translation_train: 20,
        translation_test: 10,
        rotation_train: 10,
        rotation_test: 5,
        ..small()
    };
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    export(&config, &a, &|_| {}).unwrap();
    export(&config, &b, &|_| {}).unwrap();
    for subset in ["translation", "rotation"] {
        let path = |root: &std::path::Path| root.join(subset).join("train").join("labels.csv");
        assert_eq!(
            std::fs::read(path(&a)).unwrap(),
            std::fs::read(path(&b)).unwrap()
        );
        let csv = std::fs::read_to_string(path(&a)).unwrap();
        let first = csv
            .lines()
            .nth(1)
            .unwrap()
            .split(',')
            .next()
            .unwrap()
            .to_string();
        let image = |root: &std::path::Path| {
            std::fs::read(root.join(subset).join("train").join("images").join(&first)).unwrap()
        };
        assert_eq!(image(&a), image(&b));
    }
    assert!(export(&config, &a, &|_| {}).is_err());
}

#[test]
fn the_test_split_does_not_depend_on_the_training_size() {
    let dir = tempfile::tempdir().unwrap();
    let big = DatasetConfig {
        translation_train: 60,
        rotation_train: 30,
        ..small()
    };
    let none = DatasetConfig {
        translation_train: 0,
        rotation_train: 0,
        ..small()
    };
    let (a, b) = (dir.path().join("big"), dir.path().join("none"));
    export(&big, &a, &|_| {}).unwrap();
    export(&none, &b, &|_| {}).unwrap();
    for subset in ["translation", "rotation"] {
        let csv = |root: &std::path::Path| {
            std::fs::read_to_string(root.join(subset).join("test/labels.csv")).unwrap()
        };
        assert_eq!(csv(&a), csv(&b));
        for line in csv(&a).lines().skip(1).take(5) {
            let file = line.split(',').next().unwrap();
            let image = |root: &std::path::Path| {
                std::fs::read(root.join(subset).join("test/images").join(file)).unwrap()
            };
            assert_eq!(image(&a), image(&b), "{subset}/{file}");
        }
    }
}
