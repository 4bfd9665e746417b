"""fcr_clinic.analysis"""
