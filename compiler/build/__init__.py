"""The build layer: the stage list (pipeline), the stages and their records (stages), the
figures of metrics.json (metrics), publishing into out/<name>/ (publish), the progress bar."""
