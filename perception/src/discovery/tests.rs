use super::*;

const SEED: u64 = 0xD15C_0BE7;

fn lcg(state: &mut u64) -> f32 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 40) as f32) / (1u64 << 24) as f32
}

/// Flat ground at z = -0.3 plus the top and two sides of each box `(x, y, l, w, h, yaw)` as seen from
/// a pole, sampled at ~0.1 m.
fn scene(boxes: &[(f32, f32, f32, f32, f32, f32)], rng: &mut u64) -> Vec<[f32; 3]> {
    let g = -0.3_f32;
    let mut pts = Vec::new();
    for _ in 0..40_000 {
        let x = lcg(rng) * 80.0 - 40.0;
        let y = lcg(rng) * 80.0 - 40.0;
        let inside = boxes.iter().any(|&(bx, by, l, w, _, yaw)| {
            let (s, c) = yaw.sin_cos();
            let (dx, dy) = (x - bx, y - by);
            (dx * c + dy * s).abs() < l / 2.0 && (-dx * s + dy * c).abs() < w / 2.0
        });
        if !inside {
            pts.push([x, y, g + (lcg(rng) - 0.5) * 0.03]);
        }
    }
    push_box_surfaces(&mut pts, boxes);
    pts
}

/// The top and two sides of each box `(x, y, l, w, h, yaw)` on ground at z = -0.3 as seen from a
/// pole, sampled at ~0.1 m, appended to `pts`.
fn push_box_surfaces(pts: &mut Vec<[f32; 3]>, boxes: &[(f32, f32, f32, f32, f32, f32)]) {
    let g = -0.3_f32;
    for &(bx, by, l, w, h, yaw) in boxes {
        let (s, c) = yaw.sin_cos();
        let at = |u: f32, v: f32, z: f32| [bx + u * c - v * s, by + u * s + v * c, g + z];
        let mut u = -l / 2.0;
        while u <= l / 2.0 {
            let mut v = -w / 2.0;
            while v <= w / 2.0 {
                pts.push(at(u, v, h)); // roof
                v += 0.12;
            }
            let mut z = 0.35;
            while z <= h {
                pts.push(at(u, -w / 2.0, z)); // one long side
                z += 0.12;
            }
            u += 0.12;
        }
        let mut v = -w / 2.0;
        while v <= w / 2.0 {
            let mut z = 0.35;
            while z <= h {
                pts.push(at(l / 2.0, v, z)); // the front
                z += 0.12;
            }
            v += 0.12;
        }
    }
}

fn frame(stamp_ns: i64, pts: Vec<[f32; 3]>) -> SyncFrame {
    SyncFrame {
        stamp_ns,
        clouds: vec![SensorCloud {
            sensor: 0,
            xyz_site: pts,
            origin_site: None,
            time_s: Vec::new(),
            intensity: Vec::new(),
        }],
    }
}

#[test]
fn finds_a_car_and_a_bus_with_their_dimensions_and_drops_the_ground() {
    let boxes = [
        (10.0, 5.0, 4.6, 1.9, 1.5, 0.4),
        (-15.0, -8.0, 12.0, 2.55, 3.1, -1.2),
    ];
    for clusterer in [Clusterer::MultiScale, Clusterer::SingleScale] {
        let mut rng = SEED;
        let params = DiscoveryParams {
            clusterer,
            window_frames: 1,
            ..DiscoveryParams::default()
        };
        let mut d = Discoverer::new(params, 1).unwrap();
        let (objs, stats) = d.process(&frame(1, scene(&boxes, &mut rng)));
        assert_eq!(objs.len(), 2, "{clusterer:?}: {objs:#?}");
        assert!(stats.ground_points > 35_000, "{stats:?}");
        assert_eq!(stats.clustering_error, None);
        for &(bx, by, l, w, h, _) in &boxes {
            let o = objs
                .iter()
                .find(|o| {
                    (o.fitted.centre[0] - f64::from(bx)).abs() < 0.5
                        && (o.fitted.centre[1] - f64::from(by)).abs() < 0.5
                })
                .unwrap_or_else(|| panic!("{clusterer:?}: no object at ({bx}, {by}): {objs:#?}"));
            assert!(
                (o.fitted.length_m - f64::from(l)).abs() < 0.1 * f64::from(l),
                "{o:?}"
            );
            assert!(
                (o.fitted.width_m - f64::from(w)).abs() < 0.1 * f64::from(w),
                "{o:?}"
            );
            assert!(
                (o.fitted.height_m - f64::from(h)).abs() < 0.15,
                "height from the ground: {o:?}"
            );
            assert!(o.score > 0.5, "{o:?}");
        }
    }
}

#[test]
fn failing_clustering_call_yields_no_objects_and_is_recorded() {
    let boxes = [(10.0, 5.0, 4.6, 1.9, 1.5, 0.4)];
    for clusterer in [Clusterer::MultiScale, Clusterer::SingleScale] {
        let mut rng = SEED;
        let mut params = DiscoveryParams {
            clusterer,
            window_frames: 1,
            ..DiscoveryParams::default()
        };
        // A radius DBSCAN refuses (the discoverer does not validate it up front).
        params.multi_scale.eps_m = 0.0;
        params.single_scale.eps_m = 0.0;
        let mut d = Discoverer::new(params, 1).unwrap();
        let (objs, stats) = d.process(&frame(1, scene(&boxes, &mut rng)));
        assert!(objs.is_empty(), "{clusterer:?}: {objs:#?}");
        assert_eq!(stats.objects, 0);
        assert_eq!(stats.clustering_error, Some("InvalidEps"), "{clusterer:?}");
    }
}

#[test]
fn window_aggregates_earlier_frames_and_remembers_their_sources() {
    let mut rng = SEED ^ 7;
    let params = DiscoveryParams {
        window_frames: 3,
        ..DiscoveryParams::default()
    };
    let mut d = Discoverer::new(params, 1).unwrap();
    let mut last = Vec::new();
    for k in 0..3 {
        let (objs, _) = d.process(&frame(
            k,
            scene(&[(10.0, 5.0, 4.6, 1.9, 1.5, 0.4)], &mut rng),
        ));
        last = objs;
    }
    assert_eq!(last.len(), 1, "{last:#?}");
    let o = &last[0];
    assert_eq!(o.num_frames, 3);
    let ages: Vec<u8> = o.sources.iter().map(|s| s.0).collect();
    assert_eq!(ages, vec![0, 1, 2]);
    assert_eq!(o.sources.iter().map(|s| s.2).sum::<u32>(), o.num_points);
}

#[test]
fn same_input_gives_identical_output() {
    let run = || {
        let mut rng = SEED ^ 9;
        let mut d = Discoverer::new(DiscoveryParams::default(), 1).unwrap();
        (0..2)
            .map(|k| {
                d.process(&frame(
                    k,
                    scene(&[(3.0, 3.0, 4.5, 1.8, 1.5, 1.0)], &mut rng),
                ))
                .0
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

/// A semi of `parts` `(start along its length, length, height)`, each 2.5 m wide, heading `yaw`
/// from `origin`, seen in one frame: the sorted lengths of the objects discovered.
fn semi_object_lengths(
    origin: (f32, f32),
    yaw: f32,
    parts: &[(f32, f32, f32)],
    seed: u64,
) -> Vec<f64> {
    let (s, c) = yaw.sin_cos();
    let boxes: Vec<_> = parts
        .iter()
        .map(|&(u0, l, h)| {
            let u = u0 + 0.5 * l;
            (origin.0 + u * c, origin.1 + u * s, l, 2.5, h, yaw)
        })
        .collect();
    let mut rng = seed;
    let mut d = Discoverer::new(
        DiscoveryParams {
            window_frames: 1,
            ..DiscoveryParams::default()
        },
        1,
    )
    .unwrap();
    let (objs, _) = d.process(&frame(1, scene(&boxes, &mut rng)));
    let mut lengths: Vec<f64> = objs.iter().map(|o| o.fitted.length_m).collect();
    lengths.sort_by(f64::total_cmp);
    lengths
}

#[test]
fn a_semi_longer_than_any_rigid_vehicle_is_split_into_tractor_and_trailer() {
    // Cab (2.3 m, 3.6 m tall), chassis behind it (2.7 m, 1.0 m tall), a 0.3 m gap, then a
    // 14.2 m trailer: 19.5 m in all, longer than the filter's longest vehicle (19 m), so the
    // split must come before the filter.
    let lengths = semi_object_lengths(
        (5.0, -4.0),
        0.3,
        &[(0.0, 2.3, 3.6), (2.3, 2.7, 1.0), (5.3, 14.2, 4.0)],
        SEED ^ 11,
    );
    assert_eq!(lengths.len(), 2, "{lengths:?}");
    assert!((lengths[0] - 5.0).abs() < 0.4, "tractor {lengths:?}");
    assert!((lengths[1] - 14.2).abs() < 0.4, "trailer {lengths:?}");
}

#[test]
fn scene_flow_deskews_a_moving_car_to_the_frame_stamp() {
    // A car at 10 m/s along x; each point is captured up to 0.1 s after its frame's stamp, so a
    // sweep smears it 1 m forward. With scene flow the window is aligned and every point moved
    // back to the stamp, so the box sits where the car was at the stamp and has its length.
    let speed_mps = 10.0_f32;
    let (l, w, h) = (4.6_f32, 1.9_f32, 1.5_f32);
    let run = |flow: Option<FlowParams>| {
        let mut d = Discoverer::new(
            DiscoveryParams {
                window_frames: 3,
                flow,
                ..DiscoveryParams::default()
            },
            1,
        )
        .unwrap();
        let mut rng = SEED ^ 13;
        let mut last = (Vec::new(), 0.0_f32);
        for k in 0..3_i64 {
            let x0 = -10.0 + speed_mps * 0.1 * k as f32;
            let car = scene(&[(x0, 6.0, l, w, h, 0.0)], &mut rng);
            let (mut xyz, mut time_s) = (Vec::new(), Vec::new());
            for p in car {
                // Ground points (z near -0.3) do not move; the car's do.
                let t = 0.1 * lcg(&mut rng);
                let moving = p[2] > -0.2;
                xyz.push([p[0] + if moving { speed_mps * t } else { 0.0 }, p[1], p[2]]);
                time_s.push(t);
            }
            let f = SyncFrame {
                stamp_ns: k * 100_000_000,
                clouds: vec![SensorCloud {
                    sensor: 0,
                    xyz_site: xyz,
                    origin_site: None,
                    time_s,
                    intensity: Vec::new(),
                }],
            };
            last = (d.process(&f).0, x0);
        }
        last
    };
    let (objs, x0) = run(Some(FlowParams::default()));
    let car = objs
        .iter()
        .find(|o| (o.fitted.centre[1] - 6.0).abs() < 1.0)
        .unwrap_or_else(|| panic!("no car: {objs:#?}"));
    assert!(
        (car.fitted.centre[0] - f64::from(x0)).abs() < 0.15,
        "centre {} vs {x0}",
        car.fitted.centre[0]
    );
    assert!((car.fitted.length_m - f64::from(l)).abs() < 0.25, "{car:?}");
    assert!(car.point_time_s.iter().all(|t| *t == 0.0));
    // Unaligned, the three smeared sweeps put the box elsewhere and longer.
    let (objs, _) = run(None);
    let smeared = objs
        .iter()
        .find(|o| (o.fitted.centre[1] - 6.0).abs() < 1.0)
        .expect("a car without flow");
    assert!(smeared.fitted.length_m > f64::from(l) + 1.0, "{smeared:?}");
}

#[test]
fn a_cab_clustered_apart_from_its_chassis_is_rejoined_with_it() {
    // A 0.6 m gap behind the cab: at the finest radius (0.5 m) the cab is a cluster of its own
    // and the chassis goes with the trailer. The two boxes lie end to end, so their union is
    // re-cut at the foot of the trailer's front wall. (A cab shorter than the filter's shortest
    // vehicle, 2.5 m, is never accepted on its own and so cannot be rejoined: it is lost.)
    let lengths = semi_object_lengths(
        (-8.0, 6.0),
        -0.7,
        &[(0.0, 2.6, 3.6), (3.2, 2.1, 1.0), (5.6, 13.6, 4.0)],
        SEED ^ 17,
    );
    assert_eq!(lengths.len(), 2, "{lengths:?}");
    assert!((lengths[0] - 5.3).abs() < 0.4, "tractor {lengths:?}");
    assert!((lengths[1] - 13.6).abs() < 0.4, "trailer {lengths:?}");
}

#[test]
fn box_priors_take_the_non_ground_points_inside_them() {
    let cars = [
        (10.0, 5.0, 4.6, 1.9, 1.5, 0.4),
        (-15.0, -8.0, 4.4, 1.8, 1.6, -1.2),
    ];
    let mut rng = SEED;
    let pts = scene(&cars, &mut rng);
    let mut d = Discoverer::new(DiscoveryParams::default(), 1).unwrap();
    let prior = |x: f64, y: f64, l: f64, w: f64, yaw: f64, score: f64| BoxPrior {
        centre: [x, y, -0.3 + 0.8],
        length_m: l,
        width_m: w,
        height_m: 1.6,
        yaw,
        score,
    };
    let boxes = [
        // The first car, its box given across (width > length) and reversed: it comes out as
        // a fitted box (length >= width, heading modulo pi).
        prior(
            10.1,
            4.9,
            1.9,
            4.6,
            0.4 + std::f64::consts::FRAC_PI_2 + std::f64::consts::PI,
            0.9,
        ),
        prior(-15.0, -8.0, 4.4, 1.8, -1.2, 0.6),
        // Empty road: no points above the ground, dropped.
        prior(0.0, 20.0, 4.5, 1.8, 0.0, 0.95),
        // Not a box.
        prior(f64::NAN, 0.0, 4.5, 1.8, 0.0, 0.5),
    ];
    let gather = PriorParams {
        refit: false,
        fuse_score: false,
        ..PriorParams::default()
    };
    let objs = d.objects_in_boxes(&frame(1, pts.clone()), &boxes, &gather);
    assert_eq!(objs.len(), 2, "{objs:#?}");
    assert!(objs[0].score > objs[1].score);
    for (o, &(bx, by, l, w, _, yaw)) in objs.iter().zip(&cars) {
        let f = &o.fitted;
        assert!((f.centre[0] - f64::from(bx)).abs() < 0.2, "{f:?}");
        assert!((f.length_m - f64::from(l)).abs() < 1e-6, "{f:?}");
        assert!((f.width_m - f64::from(w)).abs() < 1e-6, "{f:?}");
        assert!((f.yaw - f64::from(yaw)).abs() < 1e-6, "{f:?}");
        assert_eq!(o.num_frames, 1);
        assert_eq!(o.sources, vec![(0, 0, o.num_points)]);
        assert_eq!(o.points.len(), o.num_points as usize);
        // Every body point of the car (the scene's roof and sides), none of the ground.
        let (s, c) = (yaw.sin(), yaw.cos());
        let body = pts
            .iter()
            .filter(|p| {
                let (dx, dy) = (p[0] - bx, p[1] - by);
                (dx * c + dy * s).abs() <= l / 2.0 + 0.01
                    && (-dx * s + dy * c).abs() <= w / 2.0 + 0.01
                    && p[2] > -0.3 + 0.3
            })
            .count();
        assert_eq!(o.num_points as usize, body, "{:?}", o.fitted);
        assert!(o.points.iter().all(|p| p[2] > -0.1), "ground point kept");
    }
    // Two overlapping boxes on one car: a point is claimed once, by the higher-scored box
    // first (the other keeps only the few points beyond it).
    let twice = [
        prior(10.0, 5.0, 4.6, 1.9, 0.4, 0.5),
        prior(10.3, 5.1, 4.6, 1.9, 0.4, 0.8),
    ];
    let both = d.objects_in_boxes(&frame(2, pts.clone()), &twice, &gather);
    assert!((both[0].score - 0.8).abs() < 1e-12, "{:?}", both[0].fitted);
    let claimed: u32 = both.iter().map(|o| o.num_points).sum();
    assert_eq!(claimed, objs[0].num_points);
    assert!(both.len() < 2 || both[1].num_points * 10 < both[0].num_points);

    // Refitted: a loose detector box (too big, 0.3 m off, turned) comes out as the car's own
    // L-shape box; a box whose points fit no vehicle keeps the detector's.
    let loose = [prior(10.3, 5.2, 5.4, 2.3, 0.5, 0.9)];
    let objs = d.objects_in_boxes(&frame(3, pts.clone()), &loose, &PriorParams::default());
    let f = &objs[0].fitted;
    assert!(
        (f.length_m - 4.6).abs() < 0.2 && (f.width_m - 1.9).abs() < 0.2,
        "{f:?}"
    );
    assert!(
        (f.centre[0] - 10.0).abs() < 0.15 && (f.centre[1] - 5.0).abs() < 0.15,
        "{f:?}"
    );
    assert!((f.yaw - 0.4).abs() < 0.05, "{f:?}");
    let car_score = objs[0].score;
    let sliver = [prior(10.0, 5.0, 0.6, 0.6, 0.4, 0.9)];
    let objs = d.objects_in_boxes(&frame(4, pts), &sliver, &PriorParams::default());
    assert_eq!(objs[0].fitted.length_m, 0.6, "{:?}", objs[0].fitted);
    // Fused scores: the same detector score, but a sliver no vehicle is that small ranks far
    // below the whole car, which the points bear out.
    assert!(car_score > 0.85, "{car_score}");
    assert!(objs[0].score < 0.5 * car_score, "{}", objs[0].score);
}

/// A frame seen from a sensor at `(-40, 0)`: ground (about 6 returns per m²) everywhere but under
/// a car along +x whose rear is at x = 10 (its 4.5 m footprint hidden), of which only the rear
/// 1.6 m returned (roof and rear face), and a 1.3 m x 0.5 m post-like thing at (10, 8) with the
/// ground around it seen.
fn partial_car_and_post(rng: &mut u64) -> SyncFrame {
    let g = -0.3_f32;
    let hidden = |x: f32, y: f32| (10.0..14.5).contains(&x) && y.abs() < 0.95;
    let post = |x: f32, y: f32| (x - 10.0).abs() < 0.65 && (y - 8.0).abs() < 0.25;
    let mut pts = Vec::new();
    for _ in 0..40_000 {
        let (x, y) = (lcg(rng) * 80.0 - 40.0, lcg(rng) * 80.0 - 40.0);
        if !hidden(x, y) && !post(x, y) {
            pts.push([x, y, g + (lcg(rng) - 0.5) * 0.03]);
        }
    }
    let mut u = 0.0_f32;
    while u <= 1.6 {
        let mut v = -0.95_f32;
        while v <= 0.95 {
            pts.push([10.0 + u, v, g + 1.5]);
            v += 0.15;
        }
        u += 0.15;
    }
    let mut v = -0.95_f32;
    while v <= 0.95 {
        let mut z = 0.4_f32;
        while z <= 1.5 {
            pts.push([10.0, v, g + z]);
            z += 0.15;
        }
        v += 0.15;
    }
    let mut u = -0.65_f32;
    while u <= 0.65 {
        let mut z = 0.2_f32;
        while z <= 1.7 {
            pts.push([10.0 + u, 8.0 - 0.25, g + z]);
            z += 0.15;
        }
        u += 0.15;
    }
    let mut f = frame(1, pts);
    f.clouds[0].origin_site = Some([-40.0, 0.0, 7.0]);
    f
}

#[test]
fn a_partly_seen_car_is_completed_away_from_the_sensor_and_a_post_is_not() {
    let mut rng = SEED;
    let f = partial_car_and_post(&mut rng);
    let mut d = Discoverer::new(DiscoveryParams::default(), 1).unwrap();
    let (objs, stats) = d.process(&f);
    assert_eq!(objs.len(), 1, "the car only: {objs:#?}");
    assert_eq!(stats.completed, 1, "{stats:?}");
    let o = &objs[0].fitted;
    let p = CompletionParams::default();
    assert!((o.length_m - p.length_m).abs() < 1e-6, "{o:?}");
    assert!(o.yaw.abs() < 0.05, "along x: {o:?}");
    // The measured rear face stays where it was; the box grows away from the sensor.
    let rear = o.centre[0] - o.length_m / 2.0;
    assert!((rear - 10.0).abs() < 0.1, "rear at {rear}: {o:?}");
    assert!(o.centre[1].abs() < 0.1, "{o:?}");

    // Off: the part is too short for the filter, nothing is found.
    let off = DiscoveryParams {
        completion: CompletionParams {
            enabled: false,
            ..p
        },
        ..DiscoveryParams::default()
    };
    let mut rng = SEED;
    let (objs, stats) = Discoverer::new(off, 1)
        .unwrap()
        .process(&partial_car_and_post(&mut rng));
    assert!(objs.is_empty(), "{objs:#?}");
    assert_eq!(stats.completed, 0);
}

/// A frame seen from a sensor at `(-30, 6)`, 7.3 m above the ground (about 9 returns per m²):
/// ground everywhere but under a car at (10, 0), and a railing round a 4.5 m x 1.6 m planter at
/// (-10, 8) (rails from 0.7 to 1.2 m up) with the ground inside it seen.
fn car_and_railing(rng: &mut u64) -> SyncFrame {
    let g = -0.3_f32;
    let under_car = |x: f32, y: f32| (x - 10.0).abs() < 2.25 && y.abs() < 0.9;
    let mut pts = Vec::new();
    for _ in 0..60_000 {
        let (x, y) = (lcg(rng) * 80.0 - 40.0, lcg(rng) * 80.0 - 40.0);
        if !under_car(x, y) {
            pts.push([x, y, g + (lcg(rng) - 0.5) * 0.03]);
        }
    }
    push_box_surfaces(&mut pts, &[(10.0, 0.0, 4.5, 1.8, 1.5, 0.0)]);
    let mut rail = |x: f32, y: f32| {
        let mut z = 0.7_f32;
        while z <= 1.2 {
            pts.push([x, y, g + z]);
            z += 0.12;
        }
    };
    let mut u = -2.25_f32;
    while u <= 2.25 {
        rail(-10.0 + u, 7.2);
        rail(-10.0 + u, 8.8);
        u += 0.12;
    }
    let mut v = -0.8_f32;
    while v <= 0.8 {
        rail(-12.25, 8.0 + v);
        rail(-7.75, 8.0 + v);
        v += 0.12;
    }
    let mut f = frame(1, pts);
    f.clouds[0].origin_site = Some([-30.0, 6.0, 7.0]);
    f
}

#[test]
fn a_railing_over_open_ground_is_not_a_vehicle_and_a_car_is() {
    let mut rng = SEED;
    let mut d = Discoverer::new(DiscoveryParams::default(), 1).unwrap();
    let (objs, stats) = d.process(&car_and_railing(&mut rng));
    assert_eq!(objs.len(), 1, "the car only: {objs:#?}");
    let c = objs[0].fitted.centre;
    assert!((c[0] - 10.0).abs() < 0.3 && c[1].abs() < 0.3, "{c:?}");
    assert!(stats.open_footprints >= 1, "{stats:?}");

    // Off: the railing's box passes the dimension filter.
    let off = DiscoveryParams {
        open_footprint: FootprintParams {
            enabled: false,
            ..FootprintParams::default()
        },
        ..DiscoveryParams::default()
    };
    let mut rng = SEED;
    let (objs, stats) = Discoverer::new(off, 1)
        .unwrap()
        .process(&car_and_railing(&mut rng));
    assert_eq!(objs.len(), 2, "{objs:#?}");
    assert_eq!(stats.open_footprints, 0);
}
