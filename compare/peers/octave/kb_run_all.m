function kb_run_all(conformance_dir, golden_dir, out_dir)
  % KB_RUN_ALL  Run this Octave implementation on every conformance file and on the golden
  %   toolbox inputs; write CSVs to out_dir for compare/octave_toolbox.py to check.
  files = dir(fullfile(conformance_dir, '*.json'));
  for n = 1:numel(files)
    [~, name] = fileparts(files(n).name);
    kb_run_conformance(fullfile(conformance_dir, files(n).name), fullfile(out_dir, name));
  end
  names = {'conv9', 'conv23', 'fish6', 'fish9', 'fish23'};
  for n = 1:numel(names)
    p = load_golden(fullfile(golden_dir, ['param_' names{n} '.txt']));
    g = load_golden(fullfile(golden_dir, ['forwardproj_' names{n} '.txt']));
    m = kb_project_dirs(g(:,1), g(:,2), p);
    dlmwrite(fullfile(out_dir, ['golden_forwardproj_' names{n} '.csv']), m, 'precision', '%.17g');
    g = load_golden(fullfile(golden_dir, ['forward_cam_' names{n} '.txt']));
    m = kb_project_points(g(:,1:3), p);
    dlmwrite(fullfile(out_dir, ['golden_forward_cam_' names{n} '.csv']), m, 'precision', '%.17g');
  end
end

function a = load_golden(f)
  % golden files: '#' comment lines, then rows of numbers
  txt = fileread(f);
  lines = strsplit(txt, "\n");
  keep = lines(~cellfun(@(s) isempty(s) || s(1) == '#', lines));
  a = str2num(strjoin(keep, "\n"));
end
