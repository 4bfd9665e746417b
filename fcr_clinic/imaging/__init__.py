"""fcr_clinic.imaging"""
