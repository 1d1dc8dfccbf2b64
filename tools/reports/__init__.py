"""Reports: tables, figures and analyses read from campaign output directories."""
