"""Reports: Markdown and HTML summaries and plots of results (layer: report)."""
