"""
The tuner over the offline loop: the nodes' plant and controller loops in lockstep.

:func:`run_tuning` runs :class:`~gear_ros.loop.inprocess.InProcessLoop` (lockstep:
deterministic, equal to ``core.solve(control='sampled')`` while nothing changes), optionally
playing an operating profile, one forcing period at a time; the
:class:`~gear_ros.loop.tuner.Tuner` sees the measured ``x`` and the plant's operating point,
and its live decisions go to the controller loop's ``set_params`` (as the tuner node's go to
the controller's parameter service). The record holds every window's cost and every applied
setting with its stability abscissa, so a run can be checked afterwards.
"""
from dataclasses import replace
import math

from gear_ros.core.params import PlantTiming
from gear_ros.loop.inprocess import InProcessLoop
from gear_ros.loop.tuner import operating_point, TUNED, Tuner, with_setting
import numpy as np

LOCKSTEP = PlantTiming(mode='lockstep', wait_for_subscribers=0)


def run_tuning(plant, ctrl, params, profile=None, t_end=None, periods=None, model=None,
               trace_every=10, chains=None, table=None, unmeasured=()):
    """
    Run the tuner for ``t_end`` (sim time) or ``periods`` (of the starting forcing period).

    ``chains``: the plant's sensor, actuator and load chains, ``(SensorParams,
    ActuatorParams, LoadParams, seed)`` (``PlantLoop``'s; default ideal). The tuner sees what the
    sensor measured (as the node does: the measured joint of ``/gear/state``); the trace
    holds the true ``x``. ``model``, ``table``: the tuner's (:class:`~gear_ros.loop.tuner.Tuner`).
    ``unmeasured``: operating values (of ``sigma``, ``f0``, ``f``, ``kf``) the tuner is not
    told: it sees them at their starting values however the profile moves them (a load that
    is not measured).

    Returns a dict: ``windows`` (per window: t, cost, operating point, setting, events),
    ``applied`` (t, setting, reason, abscissa of the setting), ``trace`` (t, x every
    ``trace_every`` steps), ``final`` (the setting in force), ``state`` (the tuner's) and
    ``status`` (the plant's).
    """
    if (t_end is None) == (periods is None):
        raise ValueError('give exactly one of t_end or periods')
    loop = InProcessLoop(plant, ctrl, LOCKSTEP, profile=profile, chains=chains)
    tuner = Tuner(params, ctrl, model, table)
    start_plant = loop.plant.plant
    from gear_ros.loop.profiles import PROFILE_PARAMS
    unknown = [n for n in unmeasured if n not in PROFILE_PARAMS]
    if unknown:
        raise ValueError(f'unmeasured: {", ".join(unknown)} not among '
                         f'{", ".join(PROFILE_PARAMS)}')
    held = {n: getattr(start_plant, n) for n in unmeasured}

    def seen(p):
        return replace(p, **held) if held else p

    if profile is not None:
        # the tuner plans along the profile's ramps (the node plays the profile too)
        tuner.schedule = lambda now, then: seen(profile.plant_ahead(plant, now, then))
    if t_end is None:
        t_end = periods * start_plant.forcing_period
    n_total = int(round(t_end / plant.dt))
    applied, trace_t, trace_x, ops = [], [], [], []
    last_k = -1
    while loop.plant.k < n_total and loop.plant.status == 'running':
        current = loop.plant.plant
        n = max(1, int(round(current.forcing_period / current.dt)))
        loop.run_lockstep(min(n, n_total - loop.plant.k))
        ks, xs, xms = [], [], []
        for (k, x, _, _), (_, xm, _, _) in zip(loop.states, loop.measured):
            if k > last_k:
                ks.append(k)
                xs.append(x)
                xms.append(xm)
                last_k = k
        loop.states.clear()
        loop.measured.clear()
        if not ks:
            continue
        ks = np.asarray(ks)
        xs = np.asarray(xs)
        sel = ks % trace_every == 0
        trace_t.extend((ks[sel] * plant.dt).tolist())
        trace_x.extend(xs[sel].tolist())
        ops.append((ks[-1] * plant.dt,) + operating_point(loop.plant.plant))
        for d in tuner.feed(ks * plant.dt, np.asarray(xms), seen(loop.plant.plant)):
            if params.apply != 'live':
                continue
            new = with_setting(loop.controller.ctrl, d.setting)
            loop.controller.set_params(ctrl=new)
            applied.append({'t': d.t, 'setting': dict(zip(TUNED, d.setting)),
                            'reason': d.reason, 'cost': d.cost,
                            'abscissa': tuner.safety.abscissa(loop.plant.plant, new),
                            'f0': loop.plant.plant.f0})
    return {'windows': tuner.history, 'applied': applied,
            'trace': {'t': trace_t, 'x': trace_x}, 'operating_points': ops,
            'final': dict(zip(TUNED, (getattr(tuner.ctrl, n) for n in TUNED))),
            'state': tuner.state, 'status': loop.plant.status,
            'steps': loop.plant.k, 'forcing_period0': start_plant.forcing_period,
            'rollbacks': tuner.stats['rollbacks'],
            'max_abscissa': max((a['abscissa'] for a in applied), default=math.nan)}
