"""The build's report: report.html (page) and its WebGL viewer (viewer)."""
