"""The compiled per-message part of the channel models (docs/network.md): counter-based
random streams (`rng`), the model kernel and its parameters from the config (`model`), and
the bounded per-channel statistics (`hist`). Everything here is in `jit.KERNEL_PACKAGES`;
reading the statistics (io/channel_stats.py, io/channels.py, io/channel_figure.py) and netem
mode (transport/netem.py) live outside it, so editing them does not recompile the kernels."""
