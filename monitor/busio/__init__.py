"""busio"""
