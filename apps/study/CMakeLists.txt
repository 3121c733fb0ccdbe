# photocharge::study — the end-to-end study: STUDY.toml, the pipeline of operations, its sweeps and
# zips, the report (Markdown and the self-contained HTML page).
photocharge_module(study
  SOURCES src/study.cpp src/study_config.cpp src/study_pipeline.cpp src/study_report.cpp src/report_html.cpp src/study_sweep.cpp src/study_systematics.cpp src/study_uncertainty.cpp src/study_optimize.cpp src/study_optimize_report.cpp src/study_sensitivity.cpp
  PUBLIC_LINKS photocharge::operations photocharge::exploration)
