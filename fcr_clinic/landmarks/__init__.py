"""fcr_clinic.landmarks"""
