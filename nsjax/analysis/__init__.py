"""What reads a run directory: Frechet distances, the thesis's metrics, figures and saved
policies (thesis sections 5, 6.4 and 7.2)."""
