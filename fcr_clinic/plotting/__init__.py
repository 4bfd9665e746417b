"""fcr_clinic.plotting: matplotlib (Agg) figures from results; never computes a motion."""
import matplotlib

matplotlib.use("Agg")
