"""
The tuner with deferred searches (TunerHost) and rollback on an abrupt load change.

The host's decisions must not depend on when a search finishes or how the samples are
chunked: a run with searches finishing after a random number of polls and random chunk sizes
must decide exactly what the synchronous tuner decides. The searches here are a cheap
deterministic function of the request (what is tested is the host's ordering, not the
search, which test_tuner.py checks against a brute-force grid).
"""
from concurrent.futures import Future

from gear_ros.core.params import ControllerParams, PlantParams
from gear_ros.loop import tuner as tuner_mod
from gear_ros.loop import tuner_host
from gear_ros.loop.profiles import parse_profile
from gear_ros.loop.tune_offline import run_tuning
from gear_ros.loop.tuner import SearchResult, Tuner, TunerParams
from gear_ros.loop.tuner_host import InlineExecutor, TunerHost
import numpy as np
import pytest

PARAMS = TunerParams(window_periods=2, settle_periods=1, settle_tol=0.0, rate_g1=0.05,
                     rate_g2=0.05, rate_tau_d_T=0.05, rate_tau_v_T=0.05, model_retune=0.005)


def fake_search(req, model=None, safety=None, table=None):
    """Return a deterministic target from the request: its operating point and number."""
    s = req.plant.sigma
    theta = (0.15 + 0.3 * s, -0.1 - 0.2 * s, 0.25 + 0.1 * (req.index % 3), 0.3)
    return SearchResult(theta, 0.1, req.index % 4 == 0, 1)


@pytest.fixture
def cheap_search(monkeypatch):
    monkeypatch.setattr(tuner_mod, 'search', fake_search)
    monkeypatch.setattr(tuner_host, 'search', fake_search)


def stream(n_periods=60, seed=3):
    """Return samples of a sine whose amplitude and sigma drift: (t, x, plant) per period."""
    rng = np.random.default_rng(seed)
    out, t = [], 0.0
    for i in range(n_periods):
        plant = PlantParams(sigma=-0.1 + 0.004 * i)
        n = int(round(plant.forcing_period / plant.dt))
        ts = t + plant.dt * np.arange(n)
        amp = 0.3 + 0.05 * np.sin(0.3 * i) + 0.01 * rng.standard_normal()
        out.append((ts, 0.5 + amp * np.sin(plant.omega * ts), plant))
        t = ts[-1] + plant.dt
    return out


class LateExecutor:
    """Futures that finish only after a random number of polls (a slow worker)."""

    def __init__(self, rng):
        self.rng = rng
        self.pending = []

    def submit(self, fn, *args):
        f = LateFuture(int(self.rng.integers(0, 6)), fn, args)
        self.pending.append(f)
        return f


class LateFuture(Future):
    def __init__(self, polls, fn, args):
        super().__init__()
        self.polls, self.fn, self.args = polls, fn, args

    def done(self):
        if self.polls <= 0 and not super().done():
            self.set_result(self.fn(*self.args))
        self.polls -= 1
        return super().done()


def chunks(data, rng):
    """Regroup the periods: 1 to 8 periods per chunk (the last one's plant), random cuts."""
    out, i = [], 0
    while i < len(data):
        j = min(len(data), i + int(rng.integers(1, 9)))
        t = np.concatenate([d[0] for d in data[i:j]])
        x = np.concatenate([d[1] for d in data[i:j]])
        cuts = np.sort(rng.integers(0, t.size, 2))
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size]):
            out.append((t[a:b], x[a:b], data[j - 1][2]))
        i = j
    return out


def test_decisions_do_not_depend_on_search_time_or_chunking(cheap_search):
    data = chunks(stream(), np.random.default_rng(0))
    sync = Tuner(PARAMS, ControllerParams())
    expected = []
    for t, x, plant in data:
        expected.extend(sync.feed(t, x, plant))
    assert sync.stats['optimisations'] >= 5 and len(expected) >= 10
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        host = TunerHost(Tuner(PARAMS, ControllerParams()), LateExecutor(rng))
        got = []
        for t, x, plant in data:
            host.push(t, x, plant)
            if rng.random() < 0.5:               # polls at random moments
                got.extend(host.poll())
        for _ in range(100):
            got.extend(host.poll())
        assert host.held == 0 and not host.busy
        assert got == expected
        assert host.tuner.history == sync.history
        assert host.searches == sync.stats['optimisations']


def test_poll_never_runs_a_search_and_holds_samples_within_a_bound(cheap_search):
    class Never:
        submitted = 0

        def submit(self, fn, *args):
            Never.submitted += 1
            return Future()                  # never done

    host = TunerHost(Tuner(PARAMS, ControllerParams()), Never(), max_samples=5000)
    for t, x, plant in stream(30):
        host.push(t, x, plant)
        host.poll()
    assert Never.submitted == 1 and host.busy
    assert host.held <= 5000 + 2000 and host.dropped_samples > 0
    assert host.tuner.stats['windows'] == 1          # nothing decided past the pending one


def test_inline_host_equals_the_synchronous_tuner(cheap_search):
    data = stream(30)
    sync = Tuner(PARAMS, ControllerParams())
    host = TunerHost(Tuner(PARAMS, ControllerParams()), InlineExecutor())
    a, b = [], []
    for t, x, plant in data:
        a.extend(sync.feed(t, x, plant))
        host.push(t, x, plant)
        b.extend(host.poll())
    assert a == b and a


LOAD_STEP = parse_profile({'segments': [{'duration': 150.0},
                                        {'duration': 60.0, 'f': 0.4, 'shape': 'step'}]},
                          'step')                # the dynamic load doubles at t = 150


def test_rollback_when_the_load_steps_up():
    """ES over the offline loop; the dynamic load doubles at t = 150 (about 23 periods)."""
    profile, params = LOAD_STEP, TunerParams(method='es')
    r = run_tuning(PlantParams(), ControllerParams(), params, profile=profile, t_end=210.0)
    windows = r['windows']
    before = [w for w in windows if w['t'] < 150.0]
    after = [w for w in windows if w['t'] >= 150.0]
    assert all('rollback' not in w['events'] for w in before)
    i = next(i for i, w in enumerate(windows) if 'rollback' in w['events'])
    assert windows[i]['t'] >= 150.0 and windows[i]['t'] < 150.0 + 3 * PlantParams(
    ).forcing_period
    assert windows[i]['cost'] > params.rollback_factor * windows[i - 1]['cost']
    rb = next(a for a in r['applied'] if a['reason'] == 'rollback')
    assert tuple(rb['setting'].values()) == windows[i - 1]['setting']
    assert r['rollbacks'] >= 1 and after
    assert all(a['abscissa'] <= -params.min_margin for a in r['applied'])


def test_an_unmeasured_load_is_not_seen_by_the_tuner_and_still_rolls_back():
    """The same step with ``f`` unmeasured: the windows report f = 0.2, ES still rolls back."""
    profile, params = LOAD_STEP, TunerParams(method='es')
    seen = run_tuning(PlantParams(), ControllerParams(), params, profile=profile, t_end=210.0)
    hidden = run_tuning(PlantParams(), ControllerParams(), params, profile=profile,
                        t_end=210.0, unmeasured=('f',))
    assert {w['op'][2] for w in seen['windows']} == {0.2, 0.4}
    assert {w['op'][2] for w in hidden['windows']} == {0.2}
    # the plant ran the same step: the measured costs are the same, so is the rollback
    assert [w['cost'] for w in hidden['windows']] == [w['cost'] for w in seen['windows']]
    assert hidden['rollbacks'] == seen['rollbacks'] >= 1
    with pytest.raises(ValueError, match='unmeasured: load not among'):
        run_tuning(PlantParams(), ControllerParams(), params, t_end=10.0, unmeasured=('load',))
