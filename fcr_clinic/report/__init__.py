"""fcr_clinic.report"""
