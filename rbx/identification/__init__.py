"""Identification of model parameters from recordings: data, filters,
equation-error and output-error fits, uncertainty and excitation design.
"""

from ._data import DataError as DataError
from ._data import Recording as Recording
from ._data import load_recording as load_recording
from ._data import make_recording as make_recording
from ._excitation import ExcitationMetrics as ExcitationMetrics
from ._excitation import FourierCoefficients as FourierCoefficients
from ._excitation import design_excitation as design_excitation
from ._excitation import excitation_metrics as excitation_metrics
from ._excitation import fourier_trajectory as fourier_trajectory
from ._excitation import information_matrix as information_matrix
from ._filters import FilteredData as FilteredData
from ._filters import differentiate as differentiate
from ._filters import resample_uniform as resample_uniform
from ._filters import savgol_coefficients as savgol_coefficients
from ._filters import savgol_filter as savgol_filter
from ._identification import DerivativeData as DerivativeData
from ._identification import Estimate as Estimate
from ._identification import Parameterization as Parameterization
from ._identification import Windows as Windows
from ._identification import concat_windows as concat_windows
from ._identification import confidence_interval as confidence_interval
from ._identification import equation_error_solver as equation_error_solver
from ._identification import field_parameterization as field_parameterization
from ._identification import fit_equation_error as fit_equation_error
from ._identification import fit_output_error as fit_output_error
from ._identification import gauss_newton_uncertainty as gauss_newton_uncertainty
from ._identification import identifiable_combinations as identifiable_combinations
from ._identification import linear_least_squares as linear_least_squares
from ._identification import make_windows as make_windows
from ._identification import output_error_solver as output_error_solver
from ._identification import pad_windows as pad_windows
from ._identification import predicted_torque as predicted_torque
from ._identification import regressor as regressor
from ._identification import shooting_predictions as shooting_predictions
from ._identification import shooting_rmse as shooting_rmse
from ._identification import simulate_zoh as simulate_zoh
from ._identification import trim_windows as trim_windows
from ._identification import window_rmse as window_rmse
