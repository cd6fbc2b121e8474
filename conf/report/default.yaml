# Group `report` (motionfield.evaluation.config.ReportConfig): metrics/eval/*/*.json (+ metrics/estimator.json)
# -> reports/summary.md (+ reports/plots/) and metrics/summary.json (<task>.<method>.success_rate).
eval_dir: metrics/eval
estimator_metrics: metrics/estimator.json
estimator_plots: metrics/estimator_plots        # its PNGs are copied into reports/plots/estimator/
out_md: reports/summary.md
out_json: metrics/summary.json
tasks: [rotate, track, push, wrench, insert]
main_methods: [ours, direct, oracle]                               # paper Figure 6 right
ablation_methods: [gaussian, no_masked_noise, no_mask_aug, ours]   # paper Table 2 (full last)
ablation_tasks: [wrench, insert]                                   # the fine-grained tasks
