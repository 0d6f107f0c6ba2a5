"""Reports: self-contained HTML pages and the standard figures."""
