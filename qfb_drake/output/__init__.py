"""What a run leaves behind: log files, figures, report pages, meshcat replays, and the
measurements on logs that the experiments print."""
