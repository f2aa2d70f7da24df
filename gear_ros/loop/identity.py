"""
Who is talking: the identity each loop message carries, and the partner a loop listens to.

Every state names its plant run, ``plant:<run id>;dt=<dt>;d1=<d1>;f0=<f0>`` (``f0``: the
static load in force, which an operating profile changes; plants before it sent none); every
force names the plant run it answers and the controller that sent it,
``<plant run id>/<controller id>``. The
plant node carries these in ``header.frame_id`` (:mod:`gear_ros.nodes.conversions`).

:class:`PartnerGate` keeps the first sender it hears as the partner and turns away every other
one (a second plant, a replay, a second controller on the same topics): each is counted and
reported once per burst. A new sender becomes the partner only after the partner has been
silent for ``takeover_s`` (a restarted process). Messages without an identity (hand-made with
``ros2 topic pub``, recordings from before identities) are accepted only while no identified
partner is known.
"""
from dataclasses import dataclass
import math
import secrets

TAKEOVER_S = 1.0          # a silent partner is replaced by a new sender after this long
BURST_GAP_S = 1.0         # one report per burst of foreign messages


def new_run_id():
    """Return a fresh random run id (8 hex digits)."""
    return secrets.token_hex(4)


@dataclass(frozen=True)
class PlantIdentity:
    """
    The identity a plant's states carry: its run and what the controller must agree on.

    ``f0``: the plant's static load now (NaN: not reported), for the controller's stability
    model.
    """

    run_id: str
    dt: float
    d1: float
    f0: float = math.nan

    def encode(self):
        """Return the ``frame_id`` text."""
        load = f';f0={self.f0!r}' if math.isfinite(self.f0) else ''
        return f'plant:{self.run_id};dt={self.dt!r};d1={self.d1!r}{load}'

    @classmethod
    def parse(cls, text):
        """Return the identity in ``text``, or None when it carries none (or is malformed)."""
        if not text.startswith('plant:'):
            return None
        try:
            run_id, *fields = text[len('plant:'):].split(';')
            values = dict(f.split('=', 1) for f in fields)
            identity = cls(run_id, float(values['dt']), float(values['d1']),
                           float(values.get('f0', 'nan')))
        except (ValueError, KeyError):
            return None
        if not (run_id and math.isfinite(identity.dt) and math.isfinite(identity.d1)):
            return None
        return identity


def force_sender(plant_run_id, controller_id):
    """Return the ``frame_id`` text of a force: the plant run it answers, and its sender."""
    return f'{plant_run_id}/{controller_id}'


def parse_force_sender(text):
    """Return ``(plant run id, controller id)`` of a force's ``frame_id``, or None."""
    plant_run, sep, controller = text.partition('/')
    return (plant_run, controller) if sep and plant_run and controller else None


class PartnerGate:
    """
    The one sender a loop listens to (see the module doc).

    :meth:`check` returns ``'partner'`` (listen), ``'new'`` (a first or replacing partner:
    listen, and start over with it) or ``'foreign'`` (ignore; counted in ``foreign``).
    ``log(level, text)`` reports foreign bursts; ``what`` names the senders in the reports.
    """

    def __init__(self, clock, log, what, takeover_s=TAKEOVER_S):
        self._clock, self._log, self._what, self._takeover = clock, log, what, takeover_s
        self.partner = None
        self._last_heard = -math.inf
        self.foreign = 0
        self.foreign_senders = set()
        self._reported = -math.inf
        self._since_report = 0

    def check(self, sender):
        """Judge one message from ``sender`` (a hashable id, None for anonymous)."""
        now = self._clock.now()
        if sender == self.partner:
            self._last_heard = now
            return 'partner'
        if self.partner is None or now - self._last_heard >= self._takeover:
            if sender is None and self.partner is not None:
                return self._foreign(sender, now)
            old, self.partner, self._last_heard = self.partner, sender, now
            if old is not None:
                self._log('warning', f'{self._what} {old} fell silent: now following {sender}')
            return 'new'
        return self._foreign(sender, now)

    def foreign_message(self, sender, now=None):
        """Count (and report) a message that is foreign whoever the partner is."""
        return self._foreign(sender, self._clock.now() if now is None else now)

    def _foreign(self, sender, now):
        self.foreign += 1
        self._since_report += 1
        if len(self.foreign_senders) < 100:
            self.foreign_senders.add(sender)
        if now - self._reported >= BURST_GAP_S:
            self._log('warning', f'ignored {self._since_report} message(s) from another '
                      f'{self._what} ({sender or "without identity"}; following '
                      f'{self.partner}): two on the same topics, or a replay?')
            self._reported, self._since_report = now, 0
        return 'foreign'
