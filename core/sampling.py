"""placeholder"""
TARGET_RMSE = 1e-2
def estimate_samples(volume, tf, settings, target_rmse=TARGET_RMSE):
    return 0
