"""Matplotlib figures of trajectories and amplitude-frequency responses (no ROS)."""
import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

UNSTABLE = {'color': '0.6', 'linestyle': '--', 'linewidth': 1.0}     # legend key only
FIRST_HARMONIC = 'first-harmonic amplitude |X_1|'
HALF_P2P = 'half peak-to-peak (max x - min x) / 2'
CONTENT = 'harmonic content sqrt(sum_k>1 |X_k|^2) / |X_1|'
BIFURCATION_MARKERS = {'fold': 'o', 'period-doubling': 's', 'Neimark-Sacker': 'D'}
NOT_PERIODIC = {'marker': 'x', 'linestyle': 'none', 'markersize': 5}


def plot_response(ax, resp, color, label=None, style='-'):
    """
    Draw a :class:`multiple_scales.Response` (a first-harmonic amplitude).

    Stable branches solid, unstable ones dashed, both in the curve's ``color``.
    """
    for b in range(resp.amplitude.shape[1]):
        a = resp.amplitude[:, b]
        stable = np.where(resp.stable[:, b], a, np.nan)
        unstable = np.where(~resp.stable[:, b], a, np.nan)
        ax.plot(resp.sigma, stable, style, color=color, label=label if b == 0 else None,
                linewidth=1.2)
        ax.plot(resp.sigma, unstable, '--', color=color, linewidth=0.9)


def plot_sweeps(ax, up, down, color, quantity='half_p2p'):
    """
    Numeric sweep points of one ``quantity``: up-sweep triangles, down-sweep inverted ones.

    ``quantity``: a :class:`gear_ros.core.SweepResult` field (``'half_p2p'`` or
    ``'first_harmonic'``). Points that are not periodic have no steady value: on the
    half peak-to-peak axis they are drawn as crosses at their envelope.
    """
    for sw, marker, size, face in ((up, '^', 4, 'none'), (down, 'v', 3, color)):
        ax.plot(sw.sigma, getattr(sw, quantity), marker, color=color, markersize=size,
                markerfacecolor=face, linestyle='none')
        if quantity == 'half_p2p':
            odd = ~sw.steady & np.isfinite(sw.envelope)
            ax.plot(sw.sigma[odd], sw.envelope[odd], color=color, **NOT_PERIODIC)


def plot_branch(ax, branch, color, quantity='amplitude'):
    """Continued periodic orbits: stable parts solid, unstable parts dashed, in ``color``."""
    y = getattr(branch, quantity)
    seg = branch.stable[:-1] & branch.stable[1:]       # a segment is stable when both ends are
    start = 0
    for i in range(1, seg.size + 1):
        if i == seg.size or seg[i] != seg[start]:
            both = bool(seg[start])
            ax.plot(branch.sigma[start:i + 1], y[start:i + 1], '-' if both else '--',
                    color=color, linewidth=2.4 if both else 1.6, alpha=0.45)
            start = i


def plot_bifurcations(ax, bifurcations, color, quantity='half_p2p'):
    """Mark fold / period-doubling / Neimark-Sacker points (from ``NumericResponse``)."""
    for b in bifurcations:
        ax.plot(b['sigma'], b[quantity], BIFURCATION_MARKERS[b['kind']], color=color,
                markeredgecolor='k', markersize=7, linestyle='none', zorder=5)


def response_figure(width=15.0, height=4.8):
    """Return ``fig, (ax_first_harmonic, ax_half_p2p, ax_content)``."""
    fig, axes = plt.subplots(1, 3, figsize=(width, height),
                             gridspec_kw={'width_ratios': [3, 3, 2]})
    return fig, axes


def plot_numeric(axes, numeric, color):
    """Draw a :class:`gear_ros.core.NumericResponse` on the three :func:`response_figure` axes."""
    ax_h1, ax_pp, ax_c = axes
    if numeric.branch is not None:
        plot_branch(ax_h1, numeric.branch, color, 'first_harmonic')
        plot_branch(ax_pp, numeric.branch, color, 'amplitude')
    plot_sweeps(ax_h1, numeric.up, numeric.down, color, 'first_harmonic')
    plot_sweeps(ax_pp, numeric.up, numeric.down, color, 'half_p2p')
    bif = numeric.bifurcations()
    plot_bifurcations(ax_h1, bif, color, 'first_harmonic')
    plot_bifurcations(ax_pp, bif, color, 'half_p2p')
    for sw, marker in ((numeric.up, '^'), (numeric.down, 'v')):
        ax_c.plot(sw.sigma, sw.harmonic_content, marker, color=color, markersize=3,
                  linestyle='none', markerfacecolor='none' if marker == '^' else color)


def finish_response_figure(axes, title):
    """Axis labels (each axis names its amplitude), legend with the style keys, title."""
    ax_h1, ax_pp, ax_c = axes
    ax_h1.set_ylabel(FIRST_HARMONIC)
    ax_pp.set_ylabel(HALF_P2P)
    ax_c.set_ylabel(CONTENT)
    for ax in axes:
        ax.set_xlabel('detuning sigma (w = w0 + sigma)')
        ax.grid(alpha=0.3)
    ax_h1.set_title('first harmonic', fontsize=9)
    ax_pp.set_title('half peak-to-peak', fontsize=9)
    ax_c.set_title('harmonic content (numeric sweeps)', fontsize=9)
    handles, labels = ax_h1.get_legend_handles_labels()
    k = {'color': 'k'}
    keys = [(plt.Line2D([], [], linestyle='--', linewidth=0.9, **k), 'formula: unstable'),
            (plt.Line2D([], [], linewidth=2.4, alpha=0.45, **k), 'continued orbits: stable'),
            (plt.Line2D([], [], linestyle='--', linewidth=1.6, alpha=0.45, **k),
             'continued orbits: unstable (Floquet)'),
            (plt.Line2D([], [], marker='^', linestyle='none', markerfacecolor='none', **k),
             'sweep up'),
            (plt.Line2D([], [], marker='v', linestyle='none', **k), 'sweep down'),
            (plt.Line2D([], [], **NOT_PERIODIC, **k), 'not periodic (envelope)')]
    keys += [(plt.Line2D([], [], marker=m, linestyle='none', markerfacecolor='w',
                         markeredgecolor='k'), name) for name, m in BIFURCATION_MARKERS.items()]
    ax_h1.legend(handles, labels, fontsize=7, loc='upper left')
    ax_pp.legend([h for h, _ in keys], [n for _, n in keys], fontsize=6.5, loc='upper left')
    axes[0].figure.suptitle(title, fontsize=10)


def finish_response(ax, title):
    """Axis labels, legend with the marker key, title (one axis: half peak-to-peak)."""
    ax.set_xlabel('detuning sigma (w = w0 + sigma)')
    ax.set_ylabel(HALF_P2P)
    ax.set_title(title, fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    handles += [plt.Line2D([], [], marker='^', linestyle='none', color='k',
                           markerfacecolor='none'),
                plt.Line2D([], [], marker='v', linestyle='none', color='k')]
    labels += ['numeric sweep up', 'numeric sweep down']
    ax.legend(handles, labels, fontsize=7, loc='upper left')
    ax.grid(alpha=0.3)


def plot_run(result, path, title, periods_shown=None, forcing_period=None):
    """Time history of x and the phase portrait (x against x') of a :class:`DDEResult`."""
    fig, (ax_t, ax_p) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={'width_ratios': [2, 1]})
    ax_t.plot(result.t, result.x, linewidth=0.6)
    ax_t.set_xlabel('dimensionless time t')
    ax_t.set_ylabel('transmission error x')
    ax_t.set_title(f'{title} ({result.status})', fontsize=10)
    ax_t.grid(alpha=0.3)
    start = 0
    if periods_shown and forcing_period:
        start = np.searchsorted(result.t, result.t[-1] - periods_shown * forcing_period)
    ax_p.plot(result.x[:start + 1], result.v[:start + 1], color='0.8', linewidth=0.4,
              label='transient')
    ax_p.plot(result.x[start:], result.v[start:], linewidth=0.8, label='end of run')
    ax_p.set_xlabel('x')
    ax_p.set_ylabel("x'")
    ax_p.set_title('phase portrait', fontsize=10)
    ax_p.legend(fontsize=7)
    ax_p.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def new_figure(width=7.0, height=4.5):
    """Return a new figure with one axis."""
    return plt.subplots(figsize=(width, height))


def save(fig, path):
    """Save and close."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
