"""The mock page: books, elastica closed forms, contact regimes, and the closed loop of the paper.

The planar harness (qpflip.testing.page_loop) moves a kinematic pad with the paper's three laws
computed from synthetic taxel frames; every behaviour below comes out of the page model's
force balance, never from a timer or a stage flag.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from qpflip.errors import ConfigError, NonFiniteInputError
from qpflip.sim import page_lifted, winkler
from qpflip.sim.books import BOOKS, D_RANGE, NOMINAL_PRESS_Y, Book, get_book
from qpflip.sim.elastica import cantilever_curve, cantilever_table, hump_curve, hump_table
from qpflip.sim.pad import PadGeometry, PadPose
from qpflip.sim.page import PageModel, critical_press_force
from qpflip.sim.taxels import COUNTS_PER_NEWTON
from qpflip.testing.page_loop import LoopConfig, PlanarLoop

PAD = PadGeometry()
TABLE_I = {1: 2180, 2: 2160, 3: 5200, 4: 5440, 5: 8240, 6: 8200, 7: 9500}


def counts(newtons: float) -> float:
    return newtons * COUNTS_PER_NEWTON


def arc_length(curve: np.ndarray) -> float:
    return float(np.hypot(*np.diff(curve, axis=0).T).sum())


# ---------------------------------------------------------------- books


def test_seven_presets_in_the_physical_ranges() -> None:
    assert sorted(BOOKS) == list(range(1, 8))
    classes = {n: b.stiffness_class for n, b in BOOKS.items()}
    assert classes == {1: "low", 2: "low", 3: "medium", 4: "medium", 5: "high", 6: "high", 7: "high"}
    for n, b in BOOKS.items():
        assert D_RANGE[0] <= b.bending_stiffness <= D_RANGE[1]
        assert b.mu_finger_kinetic > b.mu_paper_static + 0.3  # rubber grips well above paper
        assert b.table_i == TABLE_I[n]
    assert all(BOOKS[n].bending_stiffness <= 8e-5 for n in (1, 2))  # thin book paper
    assert all(2e-4 * 0.9 <= BOOKS[n].bending_stiffness <= 4e-4 for n in (3, 4, 5, 6, 7))


def test_get_book_accepts_numbers_and_names_and_rejects_others() -> None:
    assert get_book(3) is BOOKS[3] and get_book("book3") is BOOKS[3]
    for bad in (0, 8, "book9", "thick"):
        with pytest.raises(ConfigError, match="unknown book"):
            get_book(bad)
    with pytest.raises(ValueError):
        get_book(8)


def test_book_validation() -> None:
    b = BOOKS[1]
    with pytest.raises(ConfigError, match="physical range"):
        dataclasses.replace(b, bending_stiffness=5e-3)
    with pytest.raises(ConfigError, match="grip"):
        dataclasses.replace(b, mu_finger_kinetic=0.4, mu_finger_static=0.4)


def test_closed_form_critical_force_grows_with_stiffness_and_falls_with_span() -> None:
    b = BOOKS[3]
    stiffer = dataclasses.replace(b, bending_stiffness=2 * b.bending_stiffness)
    assert critical_press_force(stiffer) > 1.9 * critical_press_force(b)
    assert critical_press_force(b, press_y=0.09) < critical_press_force(b, press_y=0.07)
    assert critical_press_force(b, sliding=True) > critical_press_force(b)
    with pytest.raises(ConfigError):
        critical_press_force(b, press_y=0.005)


# ---------------------------------------------------------------- elastica and Winkler


def test_hump_reduces_to_euler_for_small_shortening() -> None:
    l, b, d = 0.06, 1e-5, 1e-6
    h = hump_table().state(d, l, b)
    assert h.force == pytest.approx(4 * math.pi**2 * b / l**2, rel=1e-3)
    assert h.height == pytest.approx(2 / math.pi * math.sqrt(l * d), rel=1e-2)
    assert h.moment == pytest.approx(h.force * h.height / 2, rel=1e-3)


@pytest.mark.parametrize("d", [0.002, 0.01, 0.03])
def test_hump_curve_matches_its_closed_form(d: float) -> None:
    l, b = 0.06, 1e-5
    h = hump_table().state(d, l, b)
    c = hump_curve(h.k, l, 129)
    assert c[-1, 0] == pytest.approx(l - d, rel=2e-3)  # chord
    assert c[:, 1].max() == pytest.approx(h.height, rel=2e-3)
    assert arc_length(c) == pytest.approx(l, rel=2e-3)  # inextensible
    assert h.force > 4 * math.pi**2 * b / l**2  # post-buckling stiffening


def test_cantilever_tip_load_matches_bisshopp_drucker() -> None:
    # Horizontal cantilever, vertical tip load with alpha = P L^2 / EI = 1 (Bisshopp & Drucker
    # 1945): tip deflection 0.3017 L, horizontal shortening 0.0564 L, tip slope 0.4613 rad.
    t = cantilever_table()

    def beta(phi_t: float) -> float:  # direction of the tip force; want -pi/2 (straight down)
        return t.lookup(1.0, phi_t)[2] - phi_t + math.pi / 2

    lo, hi = 0.3, 3.0
    assert beta(lo) * beta(hi) < 0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if beta(mid) * beta(lo) > 0 else (lo, mid)
    y, z, theta, _ = t.lookup(1.0, lo)
    assert (y, z, theta) == pytest.approx((1 - 0.0564, -0.3017, -0.4613), abs=1.5e-3)
    assert cantilever_curve(1.0, lo, 2001)[-1] == pytest.approx((y, z), abs=1e-3)


@pytest.mark.parametrize("alpha,phi_t", [(5.0, 2.0), (20.0, 1.2), (45.0, 2.6)])
def test_cantilever_table_inverts(alpha: float, phi_t: float) -> None:
    t = cantilever_table()
    y, z, _, _ = t.lookup(alpha, phi_t)
    fit = t.solve((y, z), (alpha + 2.0, phi_t - 0.1))
    assert fit.converged
    assert (fit.alpha, fit.phi_t) == pytest.approx((alpha, phi_t), rel=2e-3)


def test_winkler_segment() -> None:
    a, kb = PAD.side, PAD.kb
    for u, s in [(1e-4, 0.0), (1e-4, 0.003), (1e-5, 0.05), (-1e-4, 0.05)]:
        f, m = winkler.load(u, s, a, kb)
        assert abs(m) <= f * a / 2 + 1e-15
        assert winkler.compression(f, s, a, kb) == pytest.approx(u, abs=1e-12) if f > 0 else True
        edges = PAD.column_edges()
        cols = sum(winkler.interval(u, s, edges[j], edges[j + 1], kb) for j in range(4))
        assert cols == pytest.approx(f, rel=1e-9, abs=1e-15)


def test_pad_pose_frames() -> None:
    p = PadPose(0.1, 0.03, 0.2)
    assert p.z_axis == pytest.approx((math.sin(0.2), -math.cos(0.2)))
    c, s = math.cos(0.2), math.sin(0.2)
    rot_x = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    rest = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]])  # x_F = x_W, y_F = -y_W, z_F = -z_W
    q = PadPose.from_frame(np.array([0.0, 0.1, 0.03]), rest @ rot_x)
    assert (q.y, q.z, q.theta) == pytest.approx((0.1, 0.03, 0.2))
    with pytest.raises(NonFiniteInputError):
        PadPose(math.nan, 0.0)


# ---------------------------------------------------------------- the model stepped directly


def test_pressing_straight_down_is_two_springs_in_series() -> None:
    book = BOOKS[3]
    m = PageModel(book)
    z_top = m.config.z_top
    assert not m.step(PadPose(0.07, z_top + 1e-3), 0.008).contact
    depth = 4e-4
    s = m.step(PadPose(0.07, z_top - depth), 0.008)
    k_block = book.support_modulus * PAD.side**2
    k = PAD.stiffness * k_block / (PAD.stiffness + k_block)
    assert s.contact and s.mode == "supported" and s.stuck
    assert s.normal_force == pytest.approx(k * depth, rel=1e-6)
    assert s.tangential_force == pytest.approx(0.0, abs=1e-12)
    assert s.relative_tilt == pytest.approx(0.0) and s.dragged_length == 0.0
    assert s.penetration == pytest.approx(s.normal_force / PAD.stiffness, rel=1e-6)
    assert not m.step(PadPose(0.07, z_top + 1e-3), 0.008).contact
    with pytest.raises(NonFiniteInputError):
        m.step(PadPose(0.07, z_top), -1.0)


def test_curve_spans_the_page_in_every_regime() -> None:
    loop = PlanarLoop(BOOKS[3])
    p = 1.3 * counts(critical_press_force(BOOKS[3]))
    curves = {"free": loop.contact.curve()}
    loop.rub_trial(p)
    while not loop.contact.separated:
        loop.cycle("rub", p, loop.config.v_rub)
        if loop.contact.dragged_length > 0.005 and "supported" not in curves:
            curves["supported"] = loop.contact.curve()
            height, phi = loop.contact.buckle_height, loop.contact.shape.phi
    curves["lifted"] = loop.contact.curve()
    z_top = loop.page.config.z_top
    for mode, c in curves.items():
        assert c[0] == pytest.approx((0.0, z_top)), mode
        assert arc_length(c) == pytest.approx(BOOKS[3].length, rel=0.03), mode
        assert c[:, 1].min() >= z_top - 0.003, mode
    rise = curves["supported"][:, 1].max() - z_top  # hump + heel raised by the tilted segment
    assert height - 1e-4 <= rise <= height + 0.5 * PAD.side * math.sin(abs(phi)) + 5e-4


# ---------------------------------------------------------------- closed loop (the harness)


def rub_at(book: Book, p_des: float, travel: float = 0.008):
    """Press at p_des counts and rub at that fixed force for ``travel`` metres."""
    loop = PlanarLoop(book)
    samples, _ = loop.press_and_rub(p_des, travel)
    rub = [s for s in samples if s.stage == "rub"]
    return loop, rub, rub[0].pose.theta


@pytest.mark.parametrize("n", [1, 5])
def test_below_the_critical_force_the_pad_slides(n: int) -> None:
    book = BOOKS[n]
    loop, rub, th0 = rub_at(book, 0.8 * counts(critical_press_force(book)))
    late = rub[len(rub) // 4 :]
    mu = np.array([s.mu for s in late])
    assert np.all(np.abs(mu - book.mu_finger_kinetic) < 0.05)  # kinetic rubber friction
    assert max(abs(s.pose.theta - th0) for s in rub) < math.radians(0.5)  # no tilt
    assert all(s.contact.dragged_length == 0.0 and not s.contact.stuck for s in late)


@pytest.mark.parametrize("n", [1, 5])
def test_above_the_critical_force_the_page_sticks_buckles_and_the_finger_turns(n: int) -> None:
    book = BOOKS[n]
    loop, rub, th0 = rub_at(book, 1.25 * counts(critical_press_force(book)), travel=0.006)
    assert all(s.contact.stuck for s in rub[5:])
    last = rub[-1].contact
    shear = book.mu_finger_static * last.normal_force / PAD.shear_stiffness  # rubber first
    assert 0.006 - shear - 1e-3 < last.dragged_length <= 0.006  # the page went with the pad
    span = NOMINAL_PRESS_Y - PAD.side / 2
    assert last.buckle_height == pytest.approx(2 / math.pi * math.sqrt(span * last.dragged_length), rel=0.15)
    assert last.page_angle < 0.0  # the page under the pad descends toward the free edge
    assert abs(rub[-1].pose.theta - th0) > math.radians(2.0)  # effective rubbing
    assert abs(rub[-1].pose.theta - last.page_angle) < math.radians(1.5)  # P_dif loop follows


@pytest.mark.parametrize("n", sorted(TABLE_I))
def test_adaptive_rubbing_finds_table_i(n: int) -> None:
    found = PlanarLoop(BOOKS[n]).find_critical_force()
    assert found == pytest.approx(TABLE_I[n], rel=0.15)
    assert found == pytest.approx(counts(critical_press_force(BOOKS[n])), rel=0.08)


def test_critical_force_rises_strictly_with_bending_stiffness() -> None:
    base = BOOKS[3]
    found = []
    for d in (1.0e-4, 1.6e-4, 2.4e-4, 3.4e-4):
        book = dataclasses.replace(base, bending_stiffness=d)
        found.append(PlanarLoop(book).find_critical_force(p_des_0=1500.0, dp=300.0))
    assert all(np.isfinite(found)) and np.all(np.diff(found) > 0), found


@pytest.fixture(scope="module", params=[1, 3, 7])
def episode(request):
    loop = PlanarLoop(BOOKS[request.param])
    return loop, loop.episode()


def test_separation_brings_mu_to_zero(episode) -> None:
    loop, ep = episode
    effective, separated, zero = (ep.first(k) for k in ("effective", "separated", "mu_zero"))
    assert effective and separated and zero
    assert effective[0] < separated[0] <= zero[0]
    rub = [s for s in ep.samples if s.stage == "rub" and s.t >= effective[0]]
    mu_eff = np.mean([s.mu for s in rub[:20]])
    assert mu_eff > 0.5  # sticking: the pad drags the page and the hump
    lifted = [s for s in rub if s.contact.separated]
    assert lifted and all(s.contact.support_reaction == 0.0 for s in lifted)
    assert abs(lifted[-1].mu) <= loop.config.mu_eps + 0.02  # the rub ends at mu = 0


def test_lifted_page_bends_more_under_more_force() -> None:
    # Once off the block the page is a cantilever from the spine held by the pad: pressing
    # harder raises the load parameter F s^2 / EI and turns the page's end further over,
    # and the contact point (the page's end) goes where the pad pushes it.
    book = BOOKS[3]
    loop = PlanarLoop(book)
    p = 1.3 * counts(critical_press_force(book))
    loop.rub_trial(p)
    while not loop.contact.separated:
        loop.cycle("rub", p, loop.config.v_rub)
    rows = []
    for frac in (0.1, 0.2, 0.3, 0.4):
        loop.hold(frac * p, 1.5)
        c = loop.contact
        assert c.separated and c.support_reaction == 0.0
        rows.append((c.normal_force, c.shape.alpha, abs(c.page_angle), c.contact_point[0]))
    forces, alphas, turns, tips = np.array(rows).T
    assert np.all(np.diff(forces) > 0)
    assert np.all(np.diff(alphas) > 0) and np.all(np.diff(turns) > 0)  # more force, more bend
    assert np.all(np.diff(tips) < 0)  # pushed toward the spine


def test_harness_is_deterministic_for_a_seed() -> None:
    cfg = LoopConfig(slide_threshold=0.004)
    a = PlanarLoop(BOOKS[1], cfg, seed=4).find_critical_force(p_des_0=1800.0)
    b = PlanarLoop(BOOKS[1], cfg, seed=4).find_critical_force(p_des_0=1800.0)
    assert a == b


@pytest.mark.parametrize("n", [1, 7])
def test_up_mu_has_a_local_minimum_while_the_pad_stays_on_the_lifted_page(n: int) -> None:
    # Up (paper sec. III-D) on the model: after the rub has separated the page and mu has come
    # back to 0, the pad presses at half the critical force and moves on tangentially at
    # 3 mm/s, kept perpendicular by the P_dif loop. The page is a cantilever from the spine
    # loaded by the pad and by its tail (half the weight of the lifted part, friction of the
    # part on the block). As the pad turns with the page, mu = T / N falls, passes a local
    # minimum and rises again -- from the elastica's force balance, no timer, no stage flag.
    book = BOOKS[n]
    loop = PlanarLoop(book)
    p1 = 1.3 * counts(critical_press_force(book))
    loop.rub_trial(p1)
    for _ in range(2000):
        loop.cycle("rub", p1, loop.config.v_rub)
        if loop.contact.separated and abs(loop.contact.mu) <= loop.config.mu_eps:
            break
    assert loop.contact.separated and abs(loop.contact.mu) <= loop.config.mu_eps
    up = loop.hold(0.5 * counts(critical_press_force(book)), 8.0, v_t=0.003, stage="up")
    n_on = next((i for i, s in enumerate(up) if not s.contact.contact), len(up))
    dt = loop.config.dt
    assert n_on * dt >= 2.0  # the pad stays on the page
    on = up[:n_on]
    assert all(s.contact.separated and s.contact.support_reaction == 0.0 for s in on)
    settled = on[: n_on - round(0.5 / dt)]  # the last 0.5 s: the page curls over the spine
    assert max(abs(s.contact.relative_tilt) for s in settled) < math.radians(2.0)  # perpendicular
    mu = np.array([s.contact.mu for s in on])
    i = int(np.argmin(mu))
    assert i * dt >= 0.5 and i < len(mu) - round(0.5 / dt)  # interior, not at either end
    assert mu[i] < mu[0] - 0.05 and mu[i:].max() > mu[i] + 0.03  # falls, then rises
    # what the taxels show (0.1 s moving average) has the same minimum
    k = round(0.1 / dt)
    seen = np.convolve([s.mu for s in on], np.ones(k) / k, mode="valid")
    j = int(np.argmin(seen))
    assert abs(j + k // 2 - i) * dt < 0.5 and seen[j:].max() > seen[j] + 0.02


def test_held_page_reproduces_the_clamped_hump() -> None:
    # The lifted page is held by the pad: clamped at the spine AND at the pad (tip force and
    # tip moment). Put its end where the symmetric hump puts its heel (level, on the block,
    # chord l - d): it must carry the hump's thrust P = 16 K^2 B / l^2 and end moment
    # M = 8 k K B / l, the loads the supported regime had at the switch.
    book = BOOKS[1]
    model = PageModel(book)
    ph = model._ph
    l = 0.06
    for d in (0.002, 0.006, 0.012):
        hump = ph.hump.state(d, l, ph.b)
        kk = math.sqrt(hump.force * l * l / (16.0 * ph.b))
        guess = (kk * kk, hump.max_slope - math.pi, 0.25 * l)
        sol = page_lifted.held(ph, l, l - d, ph.z_top, 0.0, guess, iters=40)
        assert sol is not None
        cl = sol[0]
        assert -cl.force * math.cos(cl.beta) == pytest.approx(hump.force, rel=0.03)
        assert abs(cl.force * math.sin(cl.beta)) < 0.03 * hump.force  # no shear: symmetric
        assert cl.moment == pytest.approx(hump.moment, rel=0.05)


@pytest.mark.parametrize("n", [1, 7])
def test_separation_keeps_the_contact_point_and_the_page_angle(n: int) -> None:
    # At the switch supported -> lifted the held page starts where the pad holds it: the contact
    # point moves < 1 mm (the rubber's relaxation, u_r = N / (K_r) with the drop of N) and the
    # page's angle at the pad < 3 deg in the step. (The normal force is NOT continuous yet: the
    # switch is the 1.3 rad tilt bound with the block still carrying V > 0, docs sec. 10.)
    book = BOOKS[n]
    loop = PlanarLoop(book)
    p = 1.3 * counts(critical_press_force(book))
    loop.rub_trial(p)
    prev = loop.contact
    for _ in range(3000):
        loop.cycle("rub", p, loop.config.v_rub)
        if loop.contact.separated:
            break
        prev = loop.contact
    c = loop.contact
    assert c.separated and not prev.separated
    jump = math.dist(c.contact_point, prev.contact_point)
    assert jump < 1e-3
    assert abs(c.page_angle - prev.page_angle) < math.radians(3.0)


def test_unrolled_held_page_newtons_match_the_reference_bit_for_bit() -> None:
    """The hot-path Newtons of the lifted page (fixed arc, and sliding on the friction cone) are
    written out on locals for speed; they must give exactly the reference's results (same
    operations in the same order), converged or not, for random starts and targets."""
    from qpflip.sim import page_clamped

    ph = PageModel(get_book(3))._ph
    rng = np.random.default_rng(0)
    converged = 0
    for _ in range(600):
        s = rng.uniform(0.05, 0.2)
        angle, reach = rng.uniform(0.05, 1.2), rng.uniform(0.6, 0.98) * s
        cy, cz = reach * math.cos(angle), ph.z_top + reach * math.sin(angle)
        psi = rng.uniform(-1.5, 2.5)
        guess = (rng.uniform(0.0, 30.0), rng.uniform(-3.0, 3.0), rng.uniform(0.3, 1.5) * s)
        cone = rng.uniform(-3.0, 3.0)
        tail = (rng.normal(0.0, 0.01), rng.normal(-0.01, 0.01), 0.0)
        fast = page_clamped.clamped(ph, s, cy, cz, psi, guess, cone=cone, tail=tail, iters=30)
        ref = page_clamped._clamped_reference(ph, s, cy, cz, psi, guess, cone=cone, tail=tail, iters=30)
        assert repr(fast) == repr(ref)
        fixed = page_clamped.clamped_fixed(ph, s, cy, cz, psi, guess, 30)
        assert repr(fixed) == repr(page_clamped._clamped_reference(ph, s, cy, cz, psi, guess, iters=30))
        converged += fast is not None
    assert converged >= 20  # the comparison covers converged solutions, not only failures


def test_trusted_pad_pose_is_the_frozen_pose_of_its_values() -> None:
    pose = PadPose.trusted(0.1, 0.03, 0.2)
    assert pose == PadPose(0.1, 0.03, 0.2) and pose.z_axis == PadPose(0.1, 0.03, 0.2).z_axis
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.y = 0.0  # type: ignore[misc]
