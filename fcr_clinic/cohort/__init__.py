"""fcr_clinic.cohort"""
