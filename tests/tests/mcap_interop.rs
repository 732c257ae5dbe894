//! Bags the project writes decode in the official MCAP reader with `mcap-ros2-support` through
//! the ros2msg schemas embedded in the file (what ROS-free tools such as Foxglove rely on):
//! every message of a simulated two-LiDAR bag, with its topics, frame ids and point counts.
//! (Imported TUMTraf bags get the same check in tests/real_data.rs when ../shared is present.)

use rsu_e2e::suite::{mcap_file, python_check, python_with, simulate, suite_bins};

#[test]
fn simulated_bag_decodes_in_the_official_mcap_reader_through_its_embedded_schemas() {
    let bins = suite_bins().unwrap_or_else(|e| panic!("{e}"));
    let Some(python) = python_with("mcap_ros2") else {
        eprintln!(
            "skipping: RSU_PYTHON with mcap-ros2-support is needed (tests/setup_env.sh makes it)"
        );
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    simulate(&bins, dir.path(), 0.5, 4);
    let mcap = mcap_file(&dir.path().join("bag"));
    let v = python_check(&python, "check_mcap_ros2.py", &[&mcap]);
    let topics = v.as_object().expect("an object");
    let clouds: Vec<&serde_json::Value> = topics
        .values()
        .filter(|t| t["schema"] == "sensor_msgs/msg/PointCloud2")
        .collect();
    assert_eq!(clouds.len(), 2, "two LiDARs: {v}");
    for c in clouds {
        assert_eq!(c["encoding"], "ros2msg", "{v}");
        assert_eq!(c["count"], 5, "{v}");
        assert!(c["points"].as_u64().unwrap() > 5 * 10_000, "{v}");
        let fields = c["fields"].as_array().unwrap();
        assert!(fields.iter().any(|f| f == "intensity"), "{v}");
    }
    let tf = &v["/tf_static"];
    assert_eq!(tf["count"], 1, "{v}");
    assert_eq!(tf["transforms"].as_array().unwrap().len(), 2, "{v}");
}
