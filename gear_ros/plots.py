"""Matplotlib figures of trajectories and amplitude-frequency responses (no ROS)."""
import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

UNSTABLE = {'color': '0.6', 'linestyle': '--', 'linewidth': 1.0}


def plot_response(ax, resp, color, label=None, style='-'):
    """Draw a :class:`multiple_scales.Response`: stable branches solid, unstable grey dashed."""
    for b in range(resp.amplitude.shape[1]):
        a = resp.amplitude[:, b]
        stable = np.where(resp.stable[:, b], a, np.nan)
        unstable = np.where(~resp.stable[:, b], a, np.nan)
        ax.plot(resp.sigma, stable, style, color=color, label=label if b == 0 else None,
                linewidth=1.6 if style == '-' else 1.0)
        ax.plot(resp.sigma, unstable, **UNSTABLE)


def plot_sweeps(ax, up, down, color):
    """Numeric steady amplitudes: up-sweep triangles, down-sweep inverted triangles."""
    ax.plot(up.sigma, up.amplitude, '^', color=color, markersize=4, markerfacecolor='none')
    ax.plot(down.sigma, down.amplitude, 'v', color=color, markersize=3)


def finish_response(ax, title):
    """Axis labels, legend with the marker key, title."""
    ax.set_xlabel('detuning sigma (w = w0 + sigma)')
    ax.set_ylabel('steady amplitude a')
    ax.set_title(title, fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    handles += [plt.Line2D([], [], **UNSTABLE),
                plt.Line2D([], [], marker='^', linestyle='none', color='k',
                           markerfacecolor='none'),
                plt.Line2D([], [], marker='v', linestyle='none', color='k')]
    labels += ['unstable branch', 'numeric sweep up', 'numeric sweep down']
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
