"""Reports: comparison reports (Markdown and self-contained HTML) and the embedded solver pick, read
from replay and closed-loop results (layer: report). Nothing below this layer imports it."""
