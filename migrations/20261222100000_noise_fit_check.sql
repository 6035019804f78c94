-- Issue 15: each curve point records the noise type its Greenhall EDF assumed (α of
-- S_y ∝ f^α, identified by the lag-1 autocorrelation), and each channel the goodness-of-fit
-- test of its IEEE 952 model (JSON of procedures' `FitCheck`). Both NULL on analyses stored
-- before; the append-only triggers are untouched (ADD COLUMN is not an UPDATE).
ALTER TABLE noise_curve_points ADD COLUMN noise_alpha INTEGER;
ALTER TABLE noise_channels ADD COLUMN fit_check TEXT;
