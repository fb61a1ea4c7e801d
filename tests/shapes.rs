//! The procedural shapes through the public API only: what the renderer, the dataset writer and
//! the training-data generators rely on (closed canonical meshes, an SDF that agrees with them,
//! reproducible and disjoint splits).

use icaps::Category;
use icaps::mesh::Mesh;
use icaps::rng::Rng;
use icaps::world::shapes::{
    self, Shape, ShapeParams, Split, check_closed_oriented, from_params, instance, signed_volume,
};
use nalgebra::{Point3, Vector3};

/// Area-weighted random points on every triangle of the mesh, buried faces included.
fn mesh_points(mesh: &Mesh, rng: &mut Rng, n: usize) -> Vec<Point3<f32>> {
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0f64;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        total += f64::from((b - a).cross(&(c - a)).norm());
        cumulative.push(total);
    }
    (0..n)
        .map(|_| {
            let x = rng.uniform() * total;
            let t = cumulative
                .partition_point(|&c| c < x)
                .min(mesh.triangles.len() - 1);
            let [a, b, c] = mesh.triangles[t].map(|i| mesh.vertices[i as usize]);
            let (mut u, mut v) = (rng.uniform_f32(), rng.uniform_f32());
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            a + (b - a) * u + (c - a) * v
        })
        .collect()
}

fn check(s: &Shape) {
    check_closed_oriented(&s.mesh).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    assert!(signed_volume(&s.mesh) > 0.0, "{}", s.name);
    let (lo, hi) = s.mesh.bounds().unwrap();
    assert!(
        (lo.coords + hi.coords).norm() < 1e-5,
        "{}: not centred",
        s.name
    );
    assert!(
        ((hi - lo).norm() - 1.0).abs() < 1e-4,
        "{}: diagonal {}",
        s.name,
        (hi - lo).norm()
    );
    let mut rng = Rng::new(8);
    // Everywhere on the mesh the SDF is ≤ 2e-3 (buried faces of interpenetrating parts are
    // inside, so negative there); most of the mesh is outer surface with |sdf| < 2e-3. Cameras
    // bury up to a quarter of their area (the body's front under the grip, the lens's back, the
    // hump's base); laptops and mugs a few per cent (hinge, feet, handle ends); the solids of
    // revolution nothing (measured over 30 training instances: 0.75, 0.95, 0.97, 1).
    let pts = mesh_points(&s.mesh, &mut rng, 2000);
    let on_surface = pts.iter().filter(|p| s.sdf(p).abs() < 2e-3).count();
    for p in &pts {
        assert!(
            s.sdf(p) <= 2e-3,
            "{}: sdf {} at mesh point {p}",
            s.name,
            s.sdf(p)
        );
    }
    let needed = match s.category {
        Category::Camera => 1400,
        Category::Laptop | Category::Mug => 1800,
        _ => 1990,
    };
    assert!(
        on_surface >= needed,
        "{}: {on_surface} of 2000 mesh points on the surface",
        s.name
    );
    // The outer-surface sampler never returns buried points.
    for p in s.sample_surface(&mut rng, 1000) {
        assert!(
            s.sdf(&p).abs() < 2e-3,
            "{}: sampled {p} has sdf {}",
            s.name,
            s.sdf(&p)
        );
    }
    // Outside the unit sphere around the box centre, the SDF is at least the distance to the box.
    for _ in 0..100 {
        let d = Vector3::new(
            rng.normal(0.0, 1.0),
            rng.normal(0.0, 1.0),
            rng.normal(0.0, 1.0),
        );
        let p = Point3::from(d.normalize() * 1.5);
        assert!(s.sdf(&p) > 0.99, "{}: sdf {} at {p}", s.name, s.sdf(&p));
    }
    let e = s.extents();
    assert!(
        (e.norm() - 1.0).abs() < 1e-4 && e.min() > 0.01,
        "{}: extents {e}",
        s.name
    );
}

#[test]
fn test_instances_are_closed_canonical_and_agree_with_their_sdf() {
    for c in Category::ALL {
        for i in 0..4 {
            let s = instance(c, Split::Test, i);
            assert_eq!(s.name, format!("{c}_test_{i:03}"));
            assert_eq!(s.category, c);
            check(&s);
        }
        check(&shapes::canonical(c));
    }
}

#[test]
fn splits_are_reproducible_and_disjoint() {
    for c in Category::ALL {
        let test: Vec<ShapeParams> = (0..5)
            .map(|i| instance(c, Split::Test, i).params().unwrap().clone())
            .collect();
        for (i, p) in test.iter().enumerate() {
            assert_eq!(instance(c, Split::Test, i).params(), Some(p));
        }
        for split in [Split::Train, Split::Val] {
            for i in 0..30 {
                let p = instance(c, split, i).params().unwrap().clone();
                assert!(!test.contains(&p), "{c} {split} {i} equals a test instance");
            }
        }
    }
    assert_eq!(serde_json::to_string(&Split::Val).unwrap(), "\"val\"");
    assert_eq!(Split::Test.to_string(), "test");
}

#[test]
fn params_from_json_rebuild_the_same_shape() {
    let s = instance(Category::Mug, Split::Train, 7);
    let json = serde_json::to_string_pretty(s.params().unwrap()).unwrap();
    let params: ShapeParams = serde_json::from_str(&json).unwrap();
    let t = from_params(&params, "mug_copy".into(), 0.15).unwrap();
    assert_eq!(t.mesh, s.mesh);
    assert_eq!(t.size_m, 0.15);
    let broken = json.replace("\"wall_m\"", "\"wall_mm\"");
    assert!(serde_json::from_str::<ShapeParams>(&broken).is_err());
}

#[test]
fn distractors_are_closed_and_belong_to_no_category() {
    let mut rng = Rng::new(21);
    for _ in 0..20 {
        let d = shapes::distractor(&mut rng);
        check_closed_oriented(&d.mesh).unwrap_or_else(|e| panic!("{}: {e}", d.name));
        let (lo, hi) = d.mesh.bounds().unwrap();
        assert!(((hi - lo).norm() - 1.0).abs() < 1e-4);
        assert!(d.name.starts_with("distractor_"));
        for p in d.sample_surface(&mut rng, 200) {
            assert!(d.sdf(&p).abs() < 2e-3);
        }
    }
}
