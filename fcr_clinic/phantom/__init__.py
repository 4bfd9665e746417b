"""fcr_clinic.phantom"""
