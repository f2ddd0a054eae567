"""Identification of model parameters from recordings: data, filters,
equation-error and output-error fits over many recordings, actuator and
sensor effects, disturbance detection, uncertainty and excitation design.
"""

from ._data import DataError as DataError
from ._data import Recording as Recording
from ._data import load_recording as load_recording
from ._data import make_recording as make_recording
from ._disturbances import Disturbances as Disturbances
from ._disturbances import detect_disturbances as detect_disturbances
from ._disturbances import disturbed_windows as disturbed_windows
from ._disturbances import imbalance_scale as imbalance_scale
from ._disturbances import torque_imbalance as torque_imbalance
from ._effects import EffectOptions as EffectOptions
from ._effects import Effects as Effects
from ._effects import ModelParams as ModelParams
from ._effects import with_effects as with_effects
from ._equation_error import DerivativeData as DerivativeData
from ._equation_error import equation_error_solver as equation_error_solver
from ._equation_error import fit_equation_error as fit_equation_error
from ._equation_error import linear_least_squares as linear_least_squares
from ._equation_error import predicted_torque as predicted_torque
from ._equation_error import regressor as regressor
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
from ._output_error import fit_output_error as fit_output_error
from ._output_error import output_error_solver as output_error_solver
from ._parameterization import Parameterization as Parameterization
from ._parameterization import field_parameterization as field_parameterization
from ._parameterization import fix_parameters as fix_parameters
from ._shooting import shooting_predictions as shooting_predictions
from ._shooting import shooting_rmse as shooting_rmse
from ._shooting import simulate_window as simulate_window
from ._shooting import simulate_zoh as simulate_zoh
from ._shooting import trim_windows as trim_windows
from ._shooting import window_rmse as window_rmse
from ._uncertainty import Estimate as Estimate
from ._uncertainty import confidence_interval as confidence_interval
from ._uncertainty import gauss_newton_uncertainty as gauss_newton_uncertainty
from ._uncertainty import identifiable_combinations as identifiable_combinations
from ._uncertainty import information_criteria as information_criteria
from ._windows import Windows as Windows
from ._windows import complete_windows as complete_windows
from ._windows import concat_windows as concat_windows
from ._windows import make_windows as make_windows
from ._windows import pad_windows as pad_windows
