//! Each move of sampler v3 on a target whose answer is known, and the same with its Hastings
//! term dropped, which must come out wrong.

use super::*;
use crate::pose::{NP2, bone_offset, ik};
use crate::sampler::kernel::{Cycle, DiagonalMove, ViewMoves, Widths};
use crate::sampler::pair::chain_rng;
use crate::skeleton::joint;
use crate::testutil::facing_pair;
use crate::view::ViewKde;

/// A latent toy: x = theta[6]; annotations `c` (centres); log target
/// -x^2/2 - (x - c_a)^2 / 2 (s = 1), so a's marginal is proportional to exp(-c_a^2 / 4).
struct ToyAnno {
    c: Vec<f64>,
    kde: ViewKde,
    /// log target(x, a, c_a); [`centred`] by default.
    log_target: fn(f64, usize, f64) -> f64,
}

/// ToyAnno's own target: -x^2/2 - (x - c_a)^2/2.
fn centred(x: f64, _: usize, c: f64) -> f64 {
    -0.5 * x * x - 0.5 * (x - c).powi(2)
}

#[derive(Clone)]
struct AnnoEval {
    x: f64,
    a: usize,
}

impl Model for ToyAnno {
    type Eval = AnnoEval;
    fn evaluate(&self, theta: &Params, _: &[View], near: Option<&AnnoEval>) -> AnnoEval {
        AnnoEval {
            x: theta.0[6],
            a: near.map_or(0, |e| e.a),
        }
    }
    fn evaluate_view(&self, _: &Params, e: &AnnoEval, _: usize, _: View) -> AnnoEval {
        e.clone()
    }
    fn log_target(&self, e: &AnnoEval) -> f64 {
        (self.log_target)(e.x, e.a, self.c[e.a])
    }
    fn kde(&self) -> &ViewKde {
        &self.kde
    }
}

impl LatentModel for ToyAnno {
    fn annotation(&self, e: &AnnoEval) -> usize {
        e.a
    }
    fn evaluate_at(&self, theta: &Params, _: &[View], a: usize, _: &AnnoEval) -> AnnoEval {
        AnnoEval { x: theta.0[6], a }
    }
    fn with_annotation(&self, _: &Params, e: &AnnoEval, a: usize) -> AnnoEval {
        AnnoEval { x: e.x, a }
    }
    fn plain(&self, theta: &Params) -> Params {
        *theta
    }
    fn invalid_joints(&self, _: &Person) -> [bool; NJ] {
        [false; NJ]
    }
    fn top_annotations(
        &self,
        _: &Params,
        e: &AnnoEval,
        k: usize,
        _: Option<(&DescriptorIndex, usize)>,
    ) -> Vec<usize> {
        let mut by: Vec<(f64, usize)> = self
            .c
            .iter()
            .enumerate()
            .map(|(a, c)| ((e.x - c).abs(), a))
            .collect();
        by.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
        by.into_iter().take(k).map(|(_, a)| a).collect()
    }
}

/// Fixed widths on a set of parameters.
struct On(Vec<(usize, f64)>);
impl<M: Model> Widths<M> for On {
    fn name(&self) -> &'static str {
        "walk"
    }
    fn state_dependent(&self) -> bool {
        false
    }
    fn widths(&self, _: &M, _: &Params, _: &M::Eval) -> [f64; NP2] {
        let mut w = [0.0; NP2];
        for &(k, s) in &self.0 {
            w[k] = s;
        }
        w
    }
}

fn kde() -> ViewKde {
    ViewKde::new(vec![View::new(0.3, 1.4)], 0.3).unwrap()
}

fn anno_frequencies(walk: AnnotationWalk, n: u64) -> Vec<f64> {
    let model = ToyAnno {
        c: vec![0.0, 0.5, 1.0, 1.5, 2.0],
        kde: kde(),
        log_target: centred,
    };
    let cycle = Cycle::new()
        .with(DiagonalMove::new(On(vec![(6, 1.5)])), 1)
        .with(walk, 1);
    let mut s = State::new(&model, Params([0.0; NP2]), vec![]);
    let mut counts = cycle.counters();
    let mut rng = chain_rng(3, 0);
    let mut freq = vec![0.0; 5];
    for t in 1..=n {
        cycle.apply(&model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
        freq[s.eval.a] += 1.0 / n as f64;
    }
    freq
}

fn star_graph() -> Arc<NeighbourGraph> {
    // Degrees 4, 2, 2, 1, 1: a walk without the degree term over-visits the hub.
    Arc::new(NeighbourGraph::from_edges(
        5,
        vec![(0, 1), (0, 2), (0, 3), (0, 4), (1, 2)],
    ))
}

#[test]
fn the_annotation_walk_samples_the_annotations_marginal() {
    let w: Vec<f64> = [0.0f64, 0.5, 1.0, 1.5, 2.0]
        .iter()
        .map(|c| (-c * c / 4.0).exp())
        .collect();
    let z: f64 = w.iter().sum();
    let freq = anno_frequencies(AnnotationWalk::new(star_graph()), 400_000);
    let expect: Vec<f64> = w.iter().map(|x| x / z).collect();
    for (f, e) in freq.iter().zip(&expect) {
        assert!((f - e).abs() < 0.01, "{freq:?} against {expect:?}");
    }
    let mut wrong = AnnotationWalk::new(star_graph());
    wrong.hastings = false;
    let freq2 = anno_frequencies(wrong, 400_000);
    assert!(
        (freq2[0] - w[0] / z).abs() > 0.04,
        "without the degrees: {freq2:?}"
    );
}

/// The exact a-marginal of [`ToyAnno`] with these centres: proportional to exp(-c^2 / 4).
fn anno_marginal(c: &[f64]) -> Vec<f64> {
    let w: Vec<f64> = c.iter().map(|c| (-c * c / 4.0).exp()).collect();
    let z: f64 = w.iter().sum();
    w.iter().map(|x| x / z).collect()
}

fn reanchor_frequencies(r: ReAnchor, n: u64) -> Vec<f64> {
    let c = vec![0.0, 0.5, 1.0, 1.5, 2.0];
    let model = ToyAnno {
        c,
        kde: kde(),
        log_target: centred,
    };
    let cycle = Cycle::new()
        .with(DiagonalMove::new(On(vec![(6, 1.5)])), 1)
        .with(r, 1);
    let mut s = State::new(&model, Params([0.0; NP2]), vec![]);
    let mut counts = cycle.counters();
    let mut rng = chain_rng(4, 0);
    let mut freq = vec![0.0; 5];
    for t in 1..=n {
        cycle.apply(&model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
        freq[s.eval.a] += 1.0 / n as f64;
    }
    freq
}

#[test]
fn re_anchoring_samples_the_annotations_marginal_only_from_within_its_set() {
    let expect = anno_marginal(&[0.0, 0.5, 1.0, 1.5, 2.0]);
    let freq = reanchor_frequencies(ReAnchor::new(2), 400_000);
    for (f, e) in freq.iter().zip(&expect) {
        assert!((f - e).abs() < 0.01, "{freq:?} against {expect:?}");
    }
    // Re-anchoring also where a is not among the candidates breaks the balance.
    let mut wrong = ReAnchor::new(2);
    wrong.require_member = false;
    let bad = reanchor_frequencies(wrong, 400_000);
    let off = bad
        .iter()
        .zip(&expect)
        .map(|(f, e)| (f - e).abs())
        .fold(0.0, f64::max);
    assert!(
        off > 0.03,
        "without the membership rule: {bad:?} against {expect:?}"
    );
}

#[test]
fn jumps_between_lifts_cross_between_annotations_that_local_moves_cannot() {
    // Two annotations whose explanations lie at x = -3 and x = +3: a Gaussian of sd 0.3 about
    // each, weights 1 : 3.
    let model = ToyAnno {
        c: vec![-3.0, 3.0],
        kde: kde(),
        log_target: |x, a, c| [1.0f64, 3.0][a].ln() - (x - c).powi(2) / (2.0 * 0.09),
    };
    let lift = |x: f64| {
        let mut t = Params([0.0; NP2]);
        t.0[6] = x;
        super::super::jump::PoolEntry {
            theta: t,
            view: View::new(0.0, 1.5),
        }
    };
    let lifts = Arc::new(Lifts::new(vec![(0, lift(-3.0)), (1, lift(3.0))]));
    let graph = Arc::new(NeighbourGraph::from_edges(2, vec![]));
    // from_edges links the two components: the jump must not count the link as a neighbour
    // here, so the graph is rebuilt without links for the test.
    let graph = Arc::new(NeighbourGraph {
        offsets: vec![0, 0, 0],
        targets: vec![],
        components: graph.components,
    });
    let mut free = [false; NP2];
    free[6] = true;
    let cycle = Cycle::new()
        .with(DiagonalMove::new(On(vec![(6, 0.3)])), 1)
        .with(AnnotationJump::new(lifts, graph, &free), 3);
    let mut start = Params([0.0; NP2]);
    start.0[6] = -3.0;
    let mut s = State::new(&model, start, vec![View::new(0.0, 1.5)]);
    let mut counts = cycle.counters();
    let mut rng = chain_rng(8, 0);
    let n = 200_000u64;
    let (mut on1, mut sum, mut sq) = (0.0, 0.0, 0.0);
    for t in 1..=n {
        cycle.apply(&model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
        on1 += f64::from(u8::from(s.eval.a == 1)) / n as f64;
        let dx = s.theta.0[6] - [-3.0, 3.0][s.eval.a];
        sum += dx / n as f64;
        sq += dx * dx / n as f64;
    }
    assert!((on1 - 0.75).abs() < 0.02, "P(a = 1) = {on1}");
    assert!(
        sum.abs() < 0.02 && (sq - 0.09).abs() < 0.01,
        "offset {sum}, {sq}"
    );
    assert!(counts[1].accepted > 1000, "{:?}", counts[1]);
}

#[test]
fn the_graph_is_symmetric_and_its_components_are_linked() {
    let g = NeighbourGraph::from_edges(7, vec![(0, 1), (1, 2), (4, 5), (5, 4), (3, 3)]);
    // Components {0,1,2}, {3}, {4,5}, {6}: four, linked 0-3, 3-4, 4-6.
    assert_eq!(g.components, 4);
    for a in 0..7 {
        for &b in g.neighbours(a) {
            assert!(g.neighbours(b as usize).contains(&(a as u32)), "{a} -> {b}");
            assert_ne!(b as usize, a);
        }
    }
    let mut seen = [false; 7];
    let mut stack = vec![0usize];
    while let Some(a) = stack.pop() {
        if !std::mem::replace(&mut seen[a], true) {
            stack.extend(g.neighbours(a).iter().map(|&b| b as usize));
        }
    }
    assert!(seen.iter().all(|s| *s), "{seen:?}");
    assert_eq!(g.links(), 2 + 1 + 3);
}

/// A toy over real pose parameters: independent Gaussians N(mu, sd^2) on some of person A's
/// swing angles (and B's root translation), a view density g(v), and a joint-limit mask that
/// marks every joint invalid except `clean` (and, with `wrist_up`, A's left elbow where A's
/// forearm points up): the reflections' eligible set is then known, and with `wrist_up` a
/// reflection of the wrist alone changes the size of the set.
struct ToyPose {
    gauss: Vec<(usize, f64, f64)>,
    clean: Vec<usize>,
    wrist_up: bool,
    kde: ViewKde,
    with_view: bool,
}

#[derive(Clone)]
struct PoseEval {
    theta: Params,
    view: Option<View>,
}

impl Model for ToyPose {
    type Eval = PoseEval;
    fn evaluate(&self, theta: &Params, views: &[View], _: Option<&PoseEval>) -> PoseEval {
        PoseEval {
            theta: *theta,
            view: views.first().copied(),
        }
    }
    fn evaluate_view(&self, theta: &Params, _: &PoseEval, _: usize, v: View) -> PoseEval {
        PoseEval {
            theta: *theta,
            view: Some(v),
        }
    }
    fn log_target(&self, e: &PoseEval) -> f64 {
        let g: f64 = self
            .gauss
            .iter()
            .map(|&(k, mu, sd)| -0.5 * ((e.theta.0[k] - mu) / sd).powi(2))
            .sum();
        let v = match (self.with_view, e.view) {
            (true, Some(v)) => self.kde.log_density(v),
            _ => 0.0,
        };
        g + v
    }
    fn kde(&self) -> &ViewKde {
        &self.kde
    }
}

impl LatentModel for ToyPose {
    fn annotation(&self, _: &PoseEval) -> usize {
        0
    }
    fn evaluate_at(&self, theta: &Params, views: &[View], _: usize, _: &PoseEval) -> PoseEval {
        self.evaluate(theta, views, None)
    }
    fn with_annotation(&self, _: &Params, e: &PoseEval, _: usize) -> PoseEval {
        e.clone()
    }
    fn plain(&self, theta: &Params) -> Params {
        *theta
    }
    fn top_annotations(
        &self,
        _: &Params,
        _: &PoseEval,
        _: usize,
        _: Option<(&DescriptorIndex, usize)>,
    ) -> Vec<usize> {
        vec![0]
    }
    fn invalid_joints(&self, person: &Person) -> [bool; NJ] {
        let mut m = [true; NJ];
        for &c in &self.clean {
            m[c] = false;
        }
        if self.wrist_up && person[joint::L_WRIST].y > person[joint::L_ELBOW].y {
            m[joint::L_ELBOW] = false;
        }
        m
    }
}

fn angles(bone: usize) -> [usize; 2] {
    let o = bone_offset(bone);
    [o, o + 1]
}

struct Moments {
    mean: Vec<f64>,
    var: Vec<f64>,
    accepted: u64,
    /// The share of steps with A's left forearm pointing up.
    up: f64,
}

fn forearm_up(theta: &Params) -> bool {
    let p = fk_person(theta.person(0));
    p[joint::L_WRIST].y > p[joint::L_ELBOW].y
}

/// The share of A's forearms pointing up when the toy's Gaussian parameters are drawn
/// independently (the exact answer, up to 1/sqrt(n)).
fn forearm_up_exact(model: &ToyPose, n: usize) -> f64 {
    let mut rng = chain_rng(5, 1);
    let base = ik(&facing_pair());
    let mut up = 0;
    for _ in 0..n {
        let mut t = base;
        for &(k, mu, sd) in &model.gauss {
            t.0[k] = mu + sd * rng.sample::<f64, _>(StandardNormal);
        }
        up += usize::from(forearm_up(&t));
    }
    up as f64 / n as f64
}

/// How a toy run is made: the walk's width, how often the view moves (0: never) and how often
/// the kernel under test.
struct Schedule {
    width: f64,
    view_every: u64,
    kernel_every: u64,
    view: View,
}

/// Runs the toy with a Gaussian walk on `walk`, local view steps and `kernel` as `plan` says;
/// the moments of `watch` (parameters) and, last, the view's phi.
fn pose_moments<K: Kernel<ToyPose>>(
    model: &ToyPose,
    walk: &[usize],
    kernel: K,
    watch: &[usize],
    plan: &Schedule,
    n: u64,
) -> Moments {
    let base = ik(&facing_pair());
    let mut start = base;
    for &(k, mu, _) in &model.gauss {
        start.0[k] = mu;
    }
    let views = vec![plan.view];
    let cycle = Cycle::new()
        .with(
            DiagonalMove::new(On(walk.iter().map(|&k| (k, plan.width)).collect())),
            1,
        )
        .with(
            ViewMoves::new(0.0, vec![0.1, 0.4]),
            if plan.view_every == 0 {
                u64::MAX
            } else {
                plan.view_every
            },
        )
        .with(kernel, plan.kernel_every);
    let mut s = State::new(model, start, views);
    let mut counts = cycle.counters();
    let mut rng = chain_rng(11, 0);
    let k = watch.len() + 1;
    let (mut sum, mut sq) = (vec![0.0; k], vec![0.0; k]);
    let mut up = 0u64;
    for t in 1..=n {
        cycle.apply(model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
        up += u64::from(forearm_up(&s.theta));
        for (i, &w) in watch.iter().enumerate() {
            sum[i] += s.theta.0[w];
            sq[i] += s.theta.0[w].powi(2);
        }
        sum[k - 1] += s.views[0].phi;
        sq[k - 1] += s.views[0].phi.powi(2);
    }
    let mean: Vec<f64> = sum.iter().map(|x| x / n as f64).collect();
    let var = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| q / n as f64 - m * m)
        .collect();
    // The counters after the walk's and the view moves' three.
    let accepted = counts[3..].iter().map(|c| c.accepted).sum();
    Moments {
        mean,
        var,
        accepted,
        up: up as f64 / n as f64,
    }
}

fn off_by(m: &Moments, expect: &[(f64, f64)]) -> f64 {
    m.mean
        .iter()
        .zip(&m.var)
        .zip(expect)
        .map(|((mu, v), (em, ev))| ((mu - em) / ev.sqrt()).abs().max((v / ev - 1.0).abs()))
        .fold(0.0, f64::max)
}

/// A view from above, so that a reflection changes a forearm's height.
const WRIST_PLAN: Schedule = Schedule {
    width: 0.15,
    view_every: 0,
    kernel_every: 1,
    view: View::new(0.3, 0.8),
};

fn wrist_toy(wrist_up: bool) -> ToyPose {
    let [a, b] = angles(joint::L_WRIST);
    let [c, d] = angles(joint::L_ELBOW);
    ToyPose {
        gauss: vec![(a, 1.0, 0.9), (b, -0.3, 0.9), (c, 0.4, 0.5), (d, 0.2, 0.5)],
        clean: if wrist_up {
            vec![joint::L_WRIST]
        } else {
            vec![joint::L_ELBOW, joint::L_WRIST]
        },
        wrist_up,
        kde: kde(),
        with_view: false,
    }
}

#[test]
fn reflections_sample_the_target_and_need_their_jacobian() {
    let model = wrist_toy(false);
    let [a, b] = angles(joint::L_WRIST);
    let [c, d] = angles(joint::L_ELBOW);
    let watch = [a, b, c, d];
    let expect: Vec<(f64, f64)> = model.gauss.iter().map(|&(_, m, s)| (m, s * s)).collect();
    let n = 300_000;
    let right = pose_moments(&model, &watch, Reflections::new(), &watch, &WRIST_PLAN, n);
    let off = off_by(&right, &expect);
    assert!(right.accepted > n / 20, "accepted {}", right.accepted);
    assert!(
        off < 0.05,
        "moments {:?} {:?} (off {off})",
        right.mean,
        right.var
    );
    let mut wrong = Reflections::new();
    wrong.jacobian = false;
    let bad = pose_moments(&model, &watch, wrong, &watch, &WRIST_PLAN, n);
    let off_bad = off_by(&bad, &expect);
    assert!(
        off_bad > 0.1,
        "without the Jacobian: {:?} {:?} (off {off_bad})",
        bad.mean,
        bad.var
    );
}

#[test]
fn reflections_need_the_eligible_sets_sizes() {
    // The wrist is clean only where its forearm points up: E(x) has 2 or 3 reflections.
    let model = wrist_toy(true);
    let [a, b] = angles(joint::L_WRIST);
    let [c, d] = angles(joint::L_ELBOW);
    let watch = [a, b, c, d];
    let expect: Vec<(f64, f64)> = model.gauss.iter().map(|&(_, m, s)| (m, s * s)).collect();
    let n = 300_000;
    let up = forearm_up_exact(&model, 1_000_000);
    let right = pose_moments(&model, &watch, Reflections::new(), &watch, &WRIST_PLAN, n);
    let off = off_by(&right, &expect);
    assert!(right.accepted > n / 20, "accepted {}", right.accepted);
    assert!(
        off < 0.05 && (right.up - up).abs() < 0.01,
        "moments {:?} {:?} (off {off}), up {} against {up}",
        right.mean,
        right.var,
        right.up
    );
    let mut wrong = Reflections::new();
    wrong.eligibility = false;
    let bad = pose_moments(&model, &watch, wrong, &watch, &WRIST_PLAN, n);
    assert!(
        (bad.up - up).abs() > 0.03,
        "without |E|: up {} against {up}",
        bad.up
    );
}

#[test]
fn a_spine_reflection_re_expresses_the_view_with_its_jacobian() {
    // Gaussians on A's spine and thorax swings; every bone of the spine's subtree is clean, so
    // reflections of the spine and thorax (which move the frame) are eligible; the view's
    // density is g, and phi's moments must be g's.
    let [a, b] = angles(joint::SPINE);
    let [c, d] = angles(joint::THORAX);
    let upper: Vec<usize> = (joint::SPINE..NJ).collect();
    let mut gauss = vec![(a, 0.2, 0.9), (b, 0.1, 0.9), (c, 0.0, 0.6), (d, 0.1, 0.6)];
    let base = ik(&facing_pair());
    for bone in joint::NECK..NJ {
        for k in angles(bone) {
            gauss.push((k, base.0[k], 1.0));
        }
    }
    let walk: Vec<usize> = gauss.iter().map(|g| g.0).collect();
    let model = ToyPose {
        gauss,
        clean: upper,
        wrist_up: false,
        kde: ViewKde::new(vec![View::new(0.3, 0.5)], 0.3).unwrap(),
        with_view: true,
    };
    let watch = [a, b];
    let expect = [(0.2, 0.81), (0.1, 0.81), (0.5, 0.09)];
    let n = 200_000;
    let plan = Schedule {
        width: 0.1,
        view_every: 8,
        kernel_every: 1,
        view: View::new(0.3, 0.5),
    };
    let spine = |bone| Reflection {
        person: 0,
        bone,
        chain: false,
    };
    let only = || Reflections::only(vec![spine(joint::SPINE), spine(joint::THORAX)]);
    let right = pose_moments(&model, &walk, only(), &watch, &plan, n);
    let off = off_by(&right, &expect);
    assert!(
        off < 0.06,
        "moments {:?} {:?} (off {off})",
        right.mean,
        right.var
    );
    // Its statistical effect without the Jacobian is weak here (the walk dominates), so the
    // spine reflection's Jacobian is checked against the map's numerical determinant below; the
    // re-expression's term alone is the depth slide's, whose test fails without it.
}

/// The spine reflection as a map of (A's swing angles of the spine's subtree, psi, phi), with
/// the view re-expressed in the new frame.
fn spine_map(theta: &Params, v: View, d: DVec3) -> (Vec<f64>, f64) {
    let (q, lj) = reflection::reflect(theta.person(0), joint::SPINE, false, d).unwrap();
    let mut t = *theta;
    t.0[6..NP].copy_from_slice(&q[6..]);
    let frame = LocalFrame::of(&fk(&t)).unwrap();
    let (w, lv) = reexpress(v, d, &frame).unwrap();
    let mut out: Vec<f64> = (joint::SPINE..NJ)
        .flat_map(|b| angles(b).map(|k| t.0[k]))
        .collect();
    out.extend([w.psi, w.phi]);
    (out, lj + lv)
}

#[test]
fn the_spine_reflections_jacobian_is_the_maps_determinant() {
    let mut theta = ik(&facing_pair());
    for bone in joint::SPINE..NJ {
        for (i, k) in angles(bone).into_iter().enumerate() {
            theta.0[k] += 0.1 * (bone as f64 - 9.0) + 0.05 * i as f64;
        }
    }
    let v = View::new(0.4, 0.7);
    let frame = LocalFrame::of(&fk(&theta)).unwrap();
    let d = frame.to_world(v.local_direction());
    let (y, lj) = spine_map(&theta, v, d);
    let coords: Vec<usize> = (joint::SPINE..NJ).flat_map(angles).collect();
    let n = coords.len() + 2;
    let h = 1e-6;
    let mut jac = nalgebra::DMatrix::<f64>::zeros(n, n);
    for c in 0..n {
        let (mut t, mut w) = (theta, v);
        match c.checked_sub(coords.len()) {
            None => t.0[coords[c]] += h,
            Some(0) => w.psi += h,
            Some(_) => w.phi += h,
        }
        // d is the state's world view direction: it moves with the view's coordinates.
        let fr = LocalFrame::of(&fk(&t)).unwrap();
        let (yy, _) = spine_map(&t, w, fr.to_world(w.local_direction()));
        for r in 0..n {
            jac[(r, c)] = (yy[r] - y[r]) / h;
        }
    }
    let det = jac.determinant().abs();
    assert!(
        (det.ln() - lj).abs() < 1e-3,
        "numerical {} against {lj}",
        det.ln()
    );
    // The view changed: the term is not the swing Jacobian alone.
    let (_, swing_only) = reflection::reflect(theta.person(0), joint::SPINE, false, d).unwrap();
    assert!((swing_only - lj).abs() > 1e-3);
}

#[test]
fn the_depth_slide_samples_the_target_and_needs_its_jacobian() {
    // Gaussians on B's root translation; the view's density g.
    let model = ToyPose {
        gauss: vec![
            (B_ROOT, 0.7, 0.3),
            (B_ROOT + 1, 0.0, 0.3),
            (B_ROOT + 2, 0.05, 0.3),
        ],
        clean: vec![],
        wrist_up: false,
        kde: ViewKde::new(vec![View::new(0.3, 0.5)], 0.3).unwrap(),
        with_view: true,
    };
    let walk = [B_ROOT, B_ROOT + 1, B_ROOT + 2];
    let expect = [(0.7, 0.09), (0.0, 0.09), (0.05, 0.09), (0.5, 0.09)];
    let n = 200_000;
    let plan = Schedule {
        width: 0.1,
        view_every: 8,
        kernel_every: 1,
        view: View::new(0.3, 0.5),
    };
    let right = pose_moments(&model, &walk, DepthSlide::new(0.5), &walk, &plan, n);
    let off = off_by(&right, &expect);
    assert!(right.accepted > n / 10, "accepted {}", right.accepted);
    assert!(
        off < 0.06,
        "moments {:?} {:?} (off {off})",
        right.mean,
        right.var
    );
    let mut wrong = DepthSlide::new(0.5);
    wrong.hastings = false;
    let bad = pose_moments(&model, &walk, wrong, &walk, &plan, n);
    let off_bad = off_by(&bad, &expect);
    assert!(
        off_bad > 0.1,
        "without the Jacobian: {:?} {:?} (off {off_bad})",
        bad.mean,
        bad.var
    );
}

#[test]
fn re_expressing_in_the_same_frame_is_the_identity_on_every_branch() {
    let f = LocalFrame::of(&facing_pair()).unwrap();
    for v in [
        View::new(0.3, 1.2),
        View::new(-2.0, 4.0),
        View::new(2.5, -0.7),
        View::new(-0.1, 7.5),
    ] {
        let d = f.to_world(v.local_direction());
        let (w, lj) = reexpress(v, d, &f).unwrap();
        assert!(
            (wrap(w.psi - v.psi)).abs() < 1e-12 && (w.phi - v.phi).abs() < 1e-12,
            "{v:?} -> {w:?}"
        );
        assert!(lj.abs() < 1e-12);
    }
}

#[test]
fn descriptor_index_finds_the_nearest_and_the_graph_is_symmetric_and_connected() {
    use crate::knowledge::Sequence;
    let pair = facing_pair();
    let clip = |name: &str, phi: f64| Sequence {
        name: name.into(),
        frames: (0..20)
            .map(|k| {
                crate::testutil::annotation_of(&pair, View::new(-3.0 + 0.3 * k as f64, phi), k)
            })
            .collect(),
    };
    let kb = KnowledgeBase::new(&[clip("a", 1.3), clip("b", 1.0)]).unwrap();
    let index = DescriptorIndex::build(&kb);
    for (i, e) in kb.entries().iter().enumerate().step_by(7) {
        let x = index.encode(&e.ic.pts);
        let mut brute: Vec<(f32, usize)> = (0..kb.len())
            .map(|j| (kmeans::dist2(&x, &index.desc[j]), j))
            .collect();
        brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let want: Vec<usize> = brute.iter().map(|b| b.1).take(5).collect();
        assert_eq!(index.nearest(&x, 5), want, "annotation {i}");
        assert_eq!(want[0], i, "an annotation is nearest itself");
        let without: Vec<usize> = want.iter().copied().filter(|&j| j != i).take(4).collect();
        assert_eq!(index.nearest_except(&x, 4, Some(i)), without);
    }
    let g = NeighbourGraph::build_with(&kb, 3, &index);
    assert_eq!(g, NeighbourGraph::build(&kb, 3), "deterministic");
    for a in 0..g.len() {
        for &b in g.neighbours(a) {
            assert!(g.neighbours(b as usize).contains(&(a as u32)), "symmetric");
        }
    }
    let mut seen = vec![false; g.len()];
    let mut todo = vec![0usize];
    while let Some(a) = todo.pop() {
        if !std::mem::replace(&mut seen[a], true) {
            todo.extend(g.neighbours(a).iter().map(|&b| b as usize));
        }
    }
    assert!(seen.iter().all(|s| *s), "connected");
}
