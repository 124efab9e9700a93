# Accuracy on the reduced-resolution presets (8-bit with noise): each case renders, reconstructs and
# scores one scene against the ground truth and the two-view SGBM baseline measured in the same run.
# The targets are those of the measurement issue; docs/accuracy.md has the full table (scripts/accuracy.sh).
set(_acc_dir ${CMAKE_CURRENT_LIST_DIR})
set(_acc_work ${CMAKE_BINARY_DIR}/accuracy)
# Honest confidence: the bad-pixel rate among confident pixels is at most half that among doubtful ones
# (vacuous when the calibrated confidence leaves under 100 cells between 0.1 and 0.5, where one cell is
# 1 % or more: ei-steps has 3 such cells once the normals-only band is calibrated; or when under 1 in
# 10 000 confident cells is bad: photo-pyramid with the normal term has 1 of 30 000), and the confidence
# is a probability: expected calibration error at most 0.15 (issue 23).
set(_honest "ours.high_conf_bad_pct < 0.01 or ours.mid_conf_bad_pct is None or ours.mid_conf_pixels < 100 or ours.high_conf_bad_pct <= 0.5 * ours.mid_conf_bad_pct")
set(_calibrated "ours.ece <= 0.15")

function(ici_accuracy_case name preset simargs)
  add_test(NAME accuracy.${name}
           COMMAND ${_acc_dir}/accuracy_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${_acc_work} ${preset} "${simargs}" ${ARGN})
  # COST: start these first, the longest tests of the suite; started last they would run with nothing
  # beside them. One slot each: ici-recon is single-threaded (ici-sim's 2 render threads take seconds).
  set_tests_properties(accuracy.${name} PROPERTIES LABELS "integration;accuracy;slow" TIMEOUT 900 COST 1000)
endfunction()

ici_accuracy_case(ei_pyramid ei-pyramid ""
  "ours.rmse_mm <= sgbm.rmse_mm / 3" "ours.completeness_pct >= 95" "${_honest}" "${_calibrated}")
ici_accuracy_case(ei_sphere_jitter ei-sphere-jitter ""
  "ours.rmse_mm <= sgbm.rmse_mm / 3" "ours.completeness_pct >= 95" "${_honest}" "${_calibrated}")
ici_accuracy_case(ei_relief ei-relief ""
  "ours.rmse_mm <= sgbm.rmse_mm / 3" "ours.completeness_pct >= 90" "${_honest}" "${_calibrated}")
# Trenches (Sensors 2022 geometry): depths, RMSE, honest confidence and completeness at the issue's
# targets. The region leaves out the floor that the walls hide from every view (docs/eval.md).
ici_accuracy_case(sensors_trenches sensors-trenches ""
  "abs(step(ours, 'trench_25um').error_mm) <= 0.0015" "abs(step(ours, 'trench_50um').error_mm) <= 0.0015"
  "abs(step(ours, 'trench_100um').error_mm) <= 0.0015" "${_honest}"
  "ours.rmse_mm <= 0.5 * sgbm.rmse_mm" "ours.completeness_pct >= 93" "region.hidden_pixels < 0.1 * region.pixels"
  "${_calibrated}")
ici_accuracy_case(ei_steps ei-steps "" "${_honest}" "ours.rmse_mm < sgbm.rmse_mm")

# Photographic textures (issue 23): what is true of today's code, not the issue's targets (docs/accuracy.md
# lists those and where we stand). Floors a little under today's numbers, so a regression shows; the
# reliability table must account for every scored cell.
set(_rel_sum "sum(b.cells for b in ours.reliability) == ours.reliability_cells and ours.reliability_cells > 0")
ici_accuracy_case(photo_pyramid photo-pyramid ""
  "ours.completeness_pct >= 90" "ours.rmse_mm <= 0.5 * sgbm.rmse_mm" "${_honest}" "${_rel_sum}"
  "ours.ece is not None and sgbm.ece is not None" "${_calibrated}")
ici_accuracy_case(photo_trenches photo-trenches ""
  "abs(step(ours, 'trench_25um').error_mm) <= 0.0015" "abs(step(ours, 'trench_50um').error_mm) <= 0.0015"
  "abs(step(ours, 'trench_100um').error_mm) <= 0.0015" "ours.rmse_mm <= sgbm.rmse_mm"
  "ours.completeness_pct >= 65" "${_rel_sum}" "region.hidden_pixels < 0.1 * region.pixels" "${_calibrated}")

# A weakly textured plate beside an embossed relief: beyond the region (the field's outer thirds, where the
# plate has no usable texture) the heights a user gets must not be wrong at a high confidence as before
# (70 % of the cells at confidence >= 0.5 off by more than the tolerance; 29 % since TGV's start ignores
# lone weak matches, docs/reconstruction.md "Where TGV starts").
ici_accuracy_case(photo_relief photo-relief ""
  "ours.completeness_pct >= 95" "ours.rmse_mm <= sgbm.rmse_mm / 3" "${_honest}" "${_calibrated}"
  "beyond_region.high_conf_bad_pct <= 40")

# A part without texture (only the sensor's noise): nothing anchors a height (tgv.anchor_limit_px), so
# the result says unknown instead of 100 % completeness at 350 um RMSE with confidence 0.8.
ici_accuracy_case(plain_plate ei-flat "--frames 40 --set texture.contrast=0"
  "ours.completeness_pct < 1" "ours.finite_pixels < 0.01 * region.pixels")

add_test(NAME accuracy.ei_flat_repeat
         COMMAND ${_acc_dir}/repeat_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${_acc_work} ei-flat 0.2)
# Its two scans are reconstructed side by side, yet it asks for one slot: asking for two, ctest started it
# last (when two slots were free at once), and it ran its 135 s nearly alone at the end of the suite.
set_tests_properties(accuracy.ei_flat_repeat PROPERTIES LABELS "integration;accuracy;slow" TIMEOUT 900 COST 1000)

# Bad input on the command line: refused with a message naming what is wrong.
foreach(_case telecentric bad-light bad-config oversampling)
  add_test(NAME recon.cli.${_case}
           COMMAND ${_acc_dir}/cli_case.sh ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${_acc_work} ${_case})
  set_tests_properties(recon.cli.${_case} PROPERTIES LABELS integration TIMEOUT 120)
endforeach()
